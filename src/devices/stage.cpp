#include "semvs/devices/stage.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace semvs {

bool StageLimits::contains(const StagePose& p) const {
  return check(p).isOk();
}

Status StageLimits::check(const StagePose& p) const {
  const auto a = p.toArray(), lo = min.toArray(), hi = max.toArray();
  static const char* names[] = {"x", "y", "z", "rx", "ry", "rz"};
  for (int i = 0; i < 6; ++i) {
    if (!std::isfinite(a[i]) || a[i] < lo[i] || a[i] > hi[i]) {
      const char* unit = i < 3 ? " m" : " deg";
      char buf[200];
      std::snprintf(buf, sizeof buf, "%s = %.6g%s is outside [%.6g, %.6g]%s", names[i], a[i], unit, lo[i],
                    hi[i], unit);
      return Status(StatusCode::kPoseUnreachable, buf);
    }
  }
  return Status::ok();
}

vpHomogeneousMatrix platformFromPose(const StagePose& pose, const Eigen::Vector3d& c) {
  const Eigen::Matrix3d R =
      rotationFromXyzFixed(deg2rad(pose.rx_deg), deg2rad(pose.ry_deg), deg2rad(pose.rz_deg));
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topLeftCorner<3, 3>() = R;
  M.topRightCorner<3, 1>() = c + Eigen::Vector3d(pose.x, pose.y, pose.z) - R * c;
  return toVisp(M);
}

StagePose poseFromPlatform(const vpHomogeneousMatrix& FMp, const Eigen::Vector3d& c) {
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

Eigen::Matrix<double, 6, 6> stageJacobian(const Eigen::Vector3d& q, const Eigen::Matrix3d& FRp,
                                          TwistFrame frame) {
  // Velocity of the platform point at F's origin: v0 = v - w x q = v + [q]x w.
  Eigen::Matrix<double, 6, 6> J = Eigen::Matrix<double, 6, 6>::Identity();
  J.topRightCorner<3, 3>() << 0, -q.z(), q.y(), q.z(), 0, -q.x(), -q.y(), q.x(), 0;
  if (frame == TwistFrame::kPlatform) {
    Eigen::Matrix<double, 6, 6> RR = Eigen::Matrix<double, 6, 6>::Zero();
    RR.topLeftCorner<3, 3>() = FRp;
    RR.bottomRightCorner<3, 3>() = FRp;
    J = J * RR;
  }
  return J;
}

Status Stage::setCommandTimeout(double) {
  return Status(StatusCode::kNotSupported, "this stage has no velocity watchdog (command timeout)");
}

double Stage::commandTimeout() const {
  return std::numeric_limits<double>::infinity();
}

Status StageBase::reference() {
  return Status(StatusCode::kNotSupported, "this stage has no referencing");
}

Status StageBase::move(const StagePose&, const MoveOptions&) {
  return Status(StatusCode::kNotSupported, "this stage has no pose moves");
}

Status StageBase::setVelocity(const vpColVector&, TwistFrame, vpColVector*) {
  return Status(StatusCode::kNotSupported, "this stage has no velocity control");
}

Status StageBase::setPivot(const Eigen::Vector3d&, PivotMode) {
  return Status(StatusCode::kNotSupported, "this stage has no settable pivot");
}

double commandTimeoutForPeriod(double period) {
  return std::max(1.5 * period, period + 0.1);
}

}  // namespace semvs
