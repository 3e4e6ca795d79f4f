#pragma once
// Eye-to-hand kinematics (docs/physics.md, Cui & Marchand): the SEM is fixed, the sample rides on the stage. A
// stage command is the twist xi = (v, w) of the pivot point in the base frame F (Stage::setVelocity with
// TwistFrame::kBase). The sample's twist at the SEM frame's origin, expressed in c, is
//   u = cV_F FJ(q) xi,   FJ = [I, [q]x; 0, I]  (q the pivot point in F),  cV_F = [R, [t]x R; 0, R] of cMf,
// and a feature s with camera-velocity interaction L changes as ds/dt = -L u (the camera moving by -u
// relative to the sample), so the Jacobian the laws use is J = -L cV_F FJ(q).

#include "semvs/core/pose.hpp"
#include "semvs/devices/stage.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <Eigen/Core>

namespace semvs {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

// aVb: maps a twist expressed in b (at b's origin) to the same motion expressed in a (at a's origin).
Matrix6d twistTransform(const vpHomogeneousMatrix& aMb);

// Pose conversions and the stage Jacobian FJ are in devices/stage.hpp (platformFromPose, pivotInBase,
// stageJacobian).

// M = cV_F FJ(q): stage command -> sample twist at c's origin in c (so J = -L M).
Matrix6d semTwistFromStageCommand(const vpHomogeneousMatrix& cMf, const Eigen::Vector3d& pivot_in_base);

// Applies a rigid displacement D given in the SEM frame to the sample: the platform pose that makes
// cMs' = D cMs, as a stage pose in the pivot chart (for look-and-move steps).
StagePose displacePlatformInSem(const StagePose& pose, const Eigen::Vector3d& pivot,
                                const vpHomogeneousMatrix& cMf, const vpHomogeneousMatrix& D);

}  // namespace semvs
