#pragma once

// The gait function moved to common (snake/common/gait_function.h) so that the gaits library,
// which may not depend on estimators, generates commands with the same math as the EKF's
// measurement model. The EKF's API keeps its snake::estimators names through these aliases.
#include "snake/common/gait_function.h"

namespace snake::estimators {

using common::BendGaussian;
using common::GaitFunction;
using common::GaitFunctionOptions;
using common::GaitJacobian;
using common::GaitModel;
using common::kMaxGaitJoints;
using common::kMaxGaitParameters;
using common::ParameterCount;
using common::PipeDiscretization;
using common::SerpenoidEquation21;
using common::SerpenoidFromEquation21;
using common::ToString;
using common::UnitGaussian;
using enum common::SerpenoidParameter;
using enum common::PipeParameter;
using common::PipeParameter;
using common::SerpenoidParameter;

}  // namespace snake::estimators
