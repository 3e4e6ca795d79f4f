#include "semvs/control/eye_to_hand.hpp"

#include <visp3/core/vpVelocityTwistMatrix.h>

namespace semvs {

Matrix6d twistTransform(const vpHomogeneousMatrix& aMb) {
  // ViSP's [R, [t]x R; 0, R], copied into Eigen for the laws' fixed-size algebra.
  const vpVelocityTwistMatrix aVb(aMb);
  Matrix6d V;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) V(i, j) = aVb[i][j];
  return V;
}

Matrix6d semTwistFromStageCommand(const vpHomogeneousMatrix& cMf, const Eigen::Vector3d& q) {
  return twistTransform(cMf) * stageJacobian(q, Eigen::Matrix3d::Identity(), TwistFrame::kBase);
}

StagePose displacePlatformInSem(const StagePose& pose, const Eigen::Vector3d& pivot,
                                const vpHomogeneousMatrix& cMf, const vpHomogeneousMatrix& D) {
  const vpHomogeneousMatrix FMp = platformFromPose(pose, pivot);
  return poseFromPlatform(cMf.inverse() * D * cMf * FMp, pivot);
}

}  // namespace semvs
