#include "semvs/camera/distortion.hpp"

#include <Eigen/LU>

namespace semvs {

const char* Distortion::parameterName(int i) {
  static const char* names[] = {"k", "skew", "s1", "s2"};
  return (i >= 0 && i < kNumParameters) ? names[i] : "?";
}

Eigen::Vector2d Distortion::apply(const Eigen::Vector2d& ab) const {
  const double a = ab.x(), b = ab.y();
  const double r2 = a * a + b * b;
  return {a + k * a * r2 + skew * b + s1 * r2, b + k * b * r2 + s2 * r2};
}

Eigen::Matrix2d Distortion::jacobianOffsets(const Eigen::Vector2d& ab) const {
  const double a = ab.x(), b = ab.y();
  const double r2 = a * a + b * b;
  Eigen::Matrix2d J;
  J(0, 0) = 1 + k * r2 + 2 * k * a * a + 2 * s1 * a;
  J(0, 1) = 2 * k * a * b + skew + 2 * s1 * b;
  J(1, 0) = 2 * k * a * b + 2 * s2 * a;
  J(1, 1) = 1 + k * r2 + 2 * k * b * b + 2 * s2 * b;
  return J;
}

Eigen::Matrix<double, 2, 4> Distortion::jacobianParameters(const Eigen::Vector2d& ab) const {
  const double a = ab.x(), b = ab.y();
  const double r2 = a * a + b * b;
  Eigen::Matrix<double, 2, 4> J;
  J << a * r2, b, r2, 0, b * r2, 0, 0, r2;
  return J;
}

bool Distortion::remove(const Eigen::Vector2d& distorted, Eigen::Vector2d* ab) const {
  Eigen::Vector2d x = distorted;
  for (int it = 0; it < 50; ++it) {
    const Eigen::Vector2d r = apply(x) - distorted;
    if (r.norm() < 1e-9) {
      *ab = x;
      return true;
    }
    x -= jacobianOffsets(x).lu().solve(r);
  }
  *ab = x;
  return (apply(x) - distorted).norm() < 1e-9;
}

}  // namespace semvs
