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

vpHomogeneousMatrix platformPose(const StagePose& pose, const Eigen::Vector3d& c) {
  const Eigen::Matrix3d R =
      rotationFromXyzFixed(deg2rad(pose.rx_deg), deg2rad(pose.ry_deg), deg2rad(pose.rz_deg));
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topLeftCorner<3, 3>() = R;
  M.topRightCorner<3, 1>() = c + Eigen::Vector3d(pose.x, pose.y, pose.z) - R * c;
  return toVisp(M);
}

StagePose stagePoseFromPlatform(const vpHomogeneousMatrix& FMp, const Eigen::Vector3d& c) {
  const Eigen::Matrix4d M = toEigen(FMp);
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = M.topRightCorner<3, 1>() - c + R * c;
  const Eigen::Vector3d r = xyzFixedFromRotation(R);
  return {t.x(), t.y(), t.z(), rad2deg(r.x()), rad2deg(r.y()), rad2deg(r.z())};
}

Eigen::Vector3d pivotInBase(const StagePose& pose, const Eigen::Vector3d& pivot, PivotMode mode) {
  if (mode == PivotMode::kFixed) return pivot;
  return pivot + Eigen::Vector3d(pose.x, pose.y, pose.z);
}

Matrix6d stageJacobianBase(const Eigen::Vector3d& q) {
  // Velocity of the platform point at F's origin: v0 = v - w x q = v + [q]x w.
  Matrix6d J = Matrix6d::Identity();
  J.topRightCorner<3, 3>() = skew(q);
  return J;
}

Matrix6d semTwistFromStageCommand(const vpHomogeneousMatrix& cMf, const Eigen::Vector3d& q) {
  return twistTransform(cMf) * stageJacobianBase(q);
}

StagePose displacePlatformInSem(const StagePose& pose, const Eigen::Vector3d& pivot,
                                const vpHomogeneousMatrix& cMf, const vpHomogeneousMatrix& D) {
  const vpHomogeneousMatrix FMp = platformPose(pose, pivot);
  return stagePoseFromPlatform(cMf.inverse() * D * cMf * FMp, pivot);
}

}  // namespace semvs
