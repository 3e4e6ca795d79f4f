#pragma once
// Poses at the boundary with the outside world. Inside, poses are vpHomogeneousMatrix with ViSP's aMb
// naming (aMb: pose of frame b in frame a) and twists are vpColVector (v, w) in SI units.

#include <visp3/core/vpColVector.h>
#include <visp3/core/vpHomogeneousMatrix.h>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <string>

namespace semvs {

constexpr double kPi = 3.14159265358979323846;
inline constexpr double deg2rad(double deg) {
  return deg * kPi / 180.0;
}
inline constexpr double rad2deg(double rad) {
  return rad * 180.0 / kPi;
}

// A SmarPod-style pose: position in metres, rotation in degrees about the fixed x, y, z axes applied in
// that order, so R = Rz(rz) Ry(ry) Rx(rx).
struct StagePose {
  double x = 0, y = 0, z = 0;                 // metres
  double rx_deg = 0, ry_deg = 0, rz_deg = 0;  // degrees

  static StagePose fromArray(const std::array<double, 6>& a) { return {a[0], a[1], a[2], a[3], a[4], a[5]}; }
  std::array<double, 6> toArray() const { return {x, y, z, rx_deg, ry_deg, rz_deg}; }
  // "x=1.000e-06 m y=... rz=0.500 deg"
  std::string toString() const;
};

// R = Rz(rz) Ry(ry) Rx(rx), angles in radians.
Eigen::Matrix3d rotationFromXyzFixed(double rx, double ry, double rz);
// Inverse of rotationFromXyzFixed (ry kept in [-90, 90] deg).
Eigen::Vector3d xyzFixedFromRotation(const Eigen::Matrix3d& R);

// Homogeneous transform with the rotation and translation of the pose (rotation about the frame origin).
vpHomogeneousMatrix toHomogeneous(const StagePose& pose);
StagePose toStagePose(const vpHomogeneousMatrix& M);

Eigen::Matrix4d toEigen(const vpHomogeneousMatrix& M);
vpHomogeneousMatrix toVisp(const Eigen::Matrix4d& M);

}  // namespace semvs
