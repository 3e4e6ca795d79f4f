#pragma once
// Where a stage goes under a velocity command: a property of the stage (its pivot chart), not of the law
// that computed the command. A loop checks the pose a little ahead against the limits before it sends a
// twist, and a stage that takes only pose targets is streamed the predicted pose (docs/stage.md).

#include "semvs/devices/stage.hpp"

#include <Eigen/Core>

namespace semvs {

// The pose after the twist xi = (v, w) (m/s, rad/s; Stage::setVelocity with TwistFrame::kBase, about the
// pivot) held for dt seconds from `pose`, to first order in the translation and exactly in the rotation
// (R = exp(w dt) R0). With a fixed pivot c the command's v is the velocity of the platform point passing
// through c, so the chart's t (the displacement of the point at c + t) moves with v + w x t.
StagePose predictPose(const StagePose& pose, const Eigen::Matrix<double, 6, 1>& xi, double dt,
                      PivotMode mode);

// The predicted pose is inside the stage's limits and reachable from here with its pivot; *next (if not
// null) gets it.
bool predictedPoseAllowed(const Stage& stage, const StagePose& pose, const Eigen::Matrix<double, 6, 1>& xi,
                          double dt, StagePose* next = nullptr);

}  // namespace semvs
