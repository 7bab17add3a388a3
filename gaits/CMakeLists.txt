# snake_gaits: parameterized gaits and compliant/torque controllers. Not built yet (issue 6).
# Depends on common only.
snake_add_library(NAME gaits DEPS snake::common)
