#include "semvs/core/pose.hpp"

#include <cmath>
#include <cstdio>

namespace semvs {

std::string StagePose::toString() const {
  char buf[200];
  std::snprintf(buf, sizeof buf, "x=%.4e m y=%.4e m z=%.4e m rx=%.4f deg ry=%.4f deg rz=%.4f deg", x, y, z,
                rx_deg, ry_deg, rz_deg);
  return buf;
}

Eigen::Matrix3d rotationFromXyzFixed(double rx, double ry, double rz) {
  return (Eigen::AngleAxisd(rz, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(ry, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(rx, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

Eigen::Vector3d xyzFixedFromRotation(const Eigen::Matrix3d& R) {
  // R = Rz Ry Rx: R(2,0) = -sin(ry), R(2,1) = cos(ry) sin(rx), R(2,2) = cos(ry) cos(rx),
  // R(1,0) = sin(rz) cos(ry), R(0,0) = cos(rz) cos(ry).
  const double ry = std::asin(std::max(-1.0, std::min(1.0, -R(2, 0))));
  const double rx = std::atan2(R(2, 1), R(2, 2));
  const double rz = std::atan2(R(1, 0), R(0, 0));
  return {rx, ry, rz};
}

vpHomogeneousMatrix toHomogeneous(const StagePose& p) {
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topLeftCorner<3, 3>() = rotationFromXyzFixed(deg2rad(p.rx_deg), deg2rad(p.ry_deg), deg2rad(p.rz_deg));
  M.topRightCorner<3, 1>() = Eigen::Vector3d(p.x, p.y, p.z);
  return toVisp(M);
}

StagePose toStagePose(const vpHomogeneousMatrix& M) {
  const Eigen::Matrix4d E = toEigen(M);
  const Eigen::Vector3d r = xyzFixedFromRotation(E.topLeftCorner<3, 3>());
  return {E(0, 3), E(1, 3), E(2, 3), rad2deg(r.x()), rad2deg(r.y()), rad2deg(r.z())};
}

Eigen::Matrix4d toEigen(const vpHomogeneousMatrix& M) {
  Eigen::Matrix4d E;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) E(i, j) = M[i][j];
  return E;
}

vpHomogeneousMatrix toVisp(const Eigen::Matrix4d& E) {
  vpHomogeneousMatrix M;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) M[i][j] = E(i, j);
  return M;
}

}  // namespace semvs
