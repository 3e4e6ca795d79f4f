#pragma once
// SEM image distortion (Cui & Marchand 2014, docs/references.md): radial k, skew gamma, spiral s1, s2.
//
// It acts on the ideal pixel offsets from the principal point, a = px x and b = py y, with r2 = a^2 + b^2:
//   u = u0 + a + k a r2 + gamma b + s1 r2
//   v = v0 + b + k b r2          + s2 r2
// so k is in 1/px^2, gamma has no unit and s1, s2 are in 1/px. Cui & Marchand's measured values (k ~ 1e-9 ..
// 1e-10, gamma ~ 0.002 .. 0.006, s ~ 1e-7 at 500x .. 5000x on 1024x768 images) are on this scale.

#include <Eigen/Core>

namespace semvs {

struct Distortion {
  double k = 0;     // radial, 1/px^2
  double skew = 0;  // gamma, dimensionless
  double s1 = 0;    // spiral along u, 1/px
  double s2 = 0;    // spiral along v, 1/px

  static constexpr int kNumParameters = 4;
  static const char* parameterName(int i);  // "k", "skew", "s1", "s2"

  bool isZero() const { return k == 0 && skew == 0 && s1 == 0 && s2 == 0; }
  Eigen::Vector4d toVector() const { return {k, skew, s1, s2}; }
  static Distortion fromVector(const Eigen::Vector4d& p) { return {p[0], p[1], p[2], p[3]}; }

  // Distorted offsets (du + a, dv + b) from ideal offsets (a, b), in pixels.
  Eigen::Vector2d apply(const Eigen::Vector2d& ab) const;
  // d(distorted)/d(a, b).
  Eigen::Matrix2d jacobianOffsets(const Eigen::Vector2d& ab) const;
  // d(distorted)/d(k, skew, s1, s2).
  Eigen::Matrix<double, 2, 4> jacobianParameters(const Eigen::Vector2d& ab) const;
  // Ideal offsets from distorted ones, by Newton's method (converges in a few steps for SEM magnitudes).
  // Returns false if it did not converge to 1e-9 px.
  bool remove(const Eigen::Vector2d& distorted, Eigen::Vector2d* ab) const;
};

}  // namespace semvs
