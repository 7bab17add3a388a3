# snake_scripting: the mission language. Not built yet (issue 7). Depends on common only.
snake_add_library(NAME scripting DEPS snake::common)
