# snake_estimators: virtual chassis, pose-and-shape filters, gait-parameter EKF, thermal model.
# Not built yet (issue 5). Depends on common only.
snake_add_library(NAME estimators DEPS snake::common)
