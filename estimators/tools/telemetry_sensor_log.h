#pragma once

#include <string>
#include <vector>

#include "snake/estimators/sensor_log.h"

// snake-estimate's second input: snaked's telemetry log (daemon/README.md, "Schema", version 2),
// read as the same SensorSteps as the CSV sensor log. A step is the run of `feedback` rows with
// one time_s (snaked writes every module of a cycle with the cycle's time); joint_rad is the
// feedback's position_rad, the IMU columns are accel_*_m_s2 and gyro_*_rad_s (NULL: missing), and
// joint_command_rad is position_rad of the `commands` row of the same time and module, if any.
namespace snake::estimators::tools {

/// True if the file starts with sqlite's 16-byte header ("SQLite format 3" and a NUL).
bool IsSqliteFile(const std::string& path);

/// @throws std::runtime_error naming the path: not readable, not a database, a schema version
/// other than 2 (version 1 has no IMU columns), a module index outside 0..63, or a module twice
/// in one step (each with the row's id).
std::vector<SensorStep> ReadTelemetrySensorLog(const std::string& path);

}  // namespace snake::estimators::tools
