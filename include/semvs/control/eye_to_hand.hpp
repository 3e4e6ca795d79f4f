#pragma once
// Eye-to-hand kinematics (PHYSICS.md, seed 000): the SEM is fixed, the sample rides on the stage. A stage
// command is the twist xi = (v, w) of the pivot point in the base frame F (Stage::setVelocity with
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

// FMp of a SmarPod pose with rotations about the pivot c: FMp = T(c + t) R T(-c).
vpHomogeneousMatrix platformPose(const StagePose& pose, const Eigen::Vector3d& pivot);
// The inverse: the pose (in the pivot chart) of a platform transform.
StagePose stagePoseFromPlatform(const vpHomogeneousMatrix& FMp, const Eigen::Vector3d& pivot);
// Where the pivot point is in F: c + t for a relative pivot (it rides with the platform), c for a fixed one.
Eigen::Vector3d pivotInBase(const StagePose& pose, const Eigen::Vector3d& pivot, PivotMode mode);

// FJ(q): pivot twist in F -> platform twist at F's origin in F.
Matrix6d stageJacobianBase(const Eigen::Vector3d& pivot_in_base);
// M = cV_F FJ(q): stage command -> sample twist at c's origin in c (so J = -L M).
Matrix6d semTwistFromStageCommand(const vpHomogeneousMatrix& cMf, const Eigen::Vector3d& pivot_in_base);

// Applies a rigid displacement D given in the SEM frame to the sample: the platform pose that makes
// cMs' = D cMs, as a stage pose in the pivot chart (for look-and-move steps).
StagePose displacePlatformInSem(const StagePose& pose, const Eigen::Vector3d& pivot,
                                const vpHomogeneousMatrix& cMf, const vpHomogeneousMatrix& D);

}  // namespace semvs
