#include "semvs/devices/stage_prediction.hpp"

#include <Eigen/Geometry>

namespace semvs {

StagePose predictPose(const StagePose& pose, const Eigen::Matrix<double, 6, 1>& xi, double dt,
                      PivotMode mode) {
  StagePose p = pose;
  Eigen::Vector3d v = xi.head<3>();
  if (mode == PivotMode::kFixed) v += xi.tail<3>().cross(Eigen::Vector3d(pose.x, pose.y, pose.z));
  p.x += v(0) * dt, p.y += v(1) * dt, p.z += v(2) * dt;
  const Eigen::Vector3d w = xi.tail<3>() * dt;
  const Eigen::Matrix3d R0 =
      rotationFromXyzFixed(deg2rad(pose.rx_deg), deg2rad(pose.ry_deg), deg2rad(pose.rz_deg));
  const Eigen::Matrix3d R = (w.norm() > 0 ? Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix()
                                          : Eigen::Matrix3d::Identity()) *
                            R0;
  const Eigen::Vector3d a = xyzFixedFromRotation(R);
  p.rx_deg = rad2deg(a.x()), p.ry_deg = rad2deg(a.y()), p.rz_deg = rad2deg(a.z());
  return p;
}

bool predictedPoseAllowed(const Stage& stage, const StagePose& pose, const Eigen::Matrix<double, 6, 1>& xi,
                          double dt, StagePose* next) {
  const StagePose p = predictPose(pose, xi, dt, stage.pivotMode());
  if (next) *next = p;
  return stage.limits().contains(p) && stage.isPoseReachable(p);
}

}  // namespace semvs
