#include "semvs/control/eye_to_hand.hpp"

namespace semvs {
namespace {

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d S;
  S << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return S;
}

}  // namespace

Matrix6d twistTransform(const vpHomogeneousMatrix& aMb) {
  const Eigen::Matrix4d M = toEigen(aMb);
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = M.topRightCorner<3, 1>();
  Matrix6d V = Matrix6d::Zero();
  V.topLeftCorner<3, 3>() = R;
  V.topRightCorner<3, 3>() = skew(t) * R;
  V.bottomRightCorner<3, 3>() = R;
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
