#pragma once
// Synthetic calibration sets for the calibration tests: pattern points projected with known poses, as the
// experiments of Cui & Marchand took them (rotations about z from 0 to 40 deg, tilts from 0 to 8 deg), plus
// Gaussian noise with a fixed seed.

#include "semvs/calibration/calibration_types.hpp"
#include "semvs/camera/distortion.hpp"
#include "semvs/core/pose.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <Eigen/Core>

#include <cmath>
#include <random>
#include <vector>

namespace semvs::test {

struct SyntheticSet {
  CalibrationProblem problem;
  std::vector<vpHomogeneousMatrix> cMo;  // truth, one per view
  double noise_rms_px = 0;               // sqrt(mean |noise|^2) per point, actually drawn
};

struct SyntheticOptions {
  bool parallel = true;
  double px = 8970.0 * 1000, py = 8970.0 * 1000 * 1.01;  // parallel: px per metre; perspective: pixels
  double u0 = 511.5, v0 = 383.5;
  double depth = 0.02;  // perspective: distance of the pattern (metres)
  Distortion distortion;
  int views = 12;
  int cols = 9, rows = 7;
  double fill = 0.6;               // pattern width over image width
  double max_tilt_deg = 8;         // tilt magnitudes 0, 1/3, 2/3, 1 of this, in turn
  double tilt_dir_range_deg = 90;  // tilt directions (stage frame) spread over [0, this)
  double max_rz_deg = 40;
  double noise_px = 0.1;  // per coordinate
  unsigned width = 1024, height = 768;
  unsigned seed = 7;
};

inline SyntheticSet makeSyntheticSet(const SyntheticOptions& o) {
  SyntheticSet s;
  s.problem.width = o.width;
  s.problem.height = o.height;
  // Pattern spacing so that the pattern spans `fill` of the image width.
  const double px_per_m = o.parallel ? o.px : o.px / o.depth;
  const double spacing = o.fill * o.width / (o.cols - 1) / px_per_m;
  for (int j = 0; j < o.rows; ++j)
    for (int i = 0; i < o.cols; ++i)
      s.problem.object_points.emplace_back((i - (o.cols - 1) / 2.0) * spacing,
                                           -(j - (o.rows - 1) / 2.0) * spacing, 0);
  std::mt19937 rng(o.seed);
  std::normal_distribution<double> noise(0.0, o.noise_px);
  double n2 = 0;
  int np = 0;
  // SEM frame: 180 deg about x from the stage frame (docs/frames.md); the stage pose R = Rz Ry Rx.
  Eigen::Matrix4d cMf = Eigen::Matrix4d::Identity();
  cMf(1, 1) = cMf(2, 2) = -1;
  cMf(2, 3) = o.parallel ? 5e-3 : o.depth;
  for (int v = 0; v < o.views; ++v) {
    const double t = o.views > 1 ? double(v) / (o.views - 1) : 0.0;
    const double tilt = deg2rad(o.max_tilt_deg * ((v % 4) / 3.0));
    const double dir = deg2rad(std::fmod(37.0 * v, o.tilt_dir_range_deg));
    Eigen::Matrix4d fMp = Eigen::Matrix4d::Identity();
    fMp.topLeftCorner<3, 3>() =
        rotationFromXyzFixed(tilt * std::cos(dir), tilt * std::sin(dir), deg2rad(o.max_rz_deg * t));
    fMp.topRightCorner<3, 1>() << 0.03 * spacing * (v % 3), -0.02 * spacing * (v % 5),
        0.1 * spacing * (v % 2);
    const Eigen::Matrix4d cMo = cMf * fMp;
    s.cMo.push_back(toVisp(cMo));
    CalibrationView view;
    view.name = "view" + std::to_string(v);
    for (const auto& X : s.problem.object_points) {
      const Eigen::Vector3d cX = cMo.topLeftCorner<3, 3>() * X + cMo.topRightCorner<3, 1>();
      Eigen::Vector2d ab = o.parallel ? Eigen::Vector2d(o.px * cX.x(), o.py * cX.y())
                                      : Eigen::Vector2d(o.px * cX.x() / cX.z(), o.py * cX.y() / cX.z());
      const Eigen::Vector2d d = o.distortion.apply(ab);
      // y first, as GCC ordered the two arguments when the figures were made: a call's arguments are
      // unsequenced (Clang goes left to right), and the data must not depend on the compiler.
      const double ey = noise(rng), ex = noise(rng);
      const Eigen::Vector2d e(ex, ey);
      n2 += e.squaredNorm();
      ++np;
      view.points.push_back(Eigen::Vector2d(o.u0, o.v0) + d + e);
    }
    s.problem.views.push_back(view);
  }
  s.noise_rms_px = std::sqrt(n2 / np);
  return s;
}

// Angle (degrees) of the rotation between two poses.
inline double rotationErrorDeg(const vpHomogeneousMatrix& a, const vpHomogeneousMatrix& b) {
  const Eigen::Matrix3d Ra = toEigen(a).topLeftCorner<3, 3>(), Rb = toEigen(b).topLeftCorner<3, 3>();
  return rad2deg(Eigen::AngleAxisd(Ra.transpose() * Rb).angle());
}

// Rotation vector (radians, camera frame) of R_estimated R_true^T.
inline Eigen::Vector3d rotationErrorVector(const vpHomogeneousMatrix& estimated,
                                           const vpHomogeneousMatrix& truth) {
  const Eigen::Matrix3d Re = toEigen(estimated).topLeftCorner<3, 3>(),
                        Rt = toEigen(truth).topLeftCorner<3, 3>();
  const Eigen::AngleAxisd aa(Re * Rt.transpose());
  return aa.angle() * aa.axis();
}

}  // namespace semvs::test
