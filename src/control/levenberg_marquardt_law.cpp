#include "semvs/control/levenberg_marquardt_law.hpp"

#include "semvs/core/status.hpp"

#include <Eigen/Cholesky>

#include <algorithm>
#include <cmath>
#include <limits>

namespace semvs {

void LevenbergMarquardtOptions::validate() const {
  if (!(mu_initial >= 0)) throw Error("LevenbergMarquardtOptions.mu_initial: must be >= 0");
  if (!(mu_decrease > 0 && mu_decrease <= 1))
    throw Error("LevenbergMarquardtOptions.mu_decrease: must be in (0, 1]");
  if (!(mu_increase >= 1)) throw Error("LevenbergMarquardtOptions.mu_increase: must be >= 1");
  if (!(increase_tolerance >= 0)) throw Error("LevenbergMarquardtOptions.increase_tolerance: must be >= 0");
  if (!(mu_min >= 0 && mu_max >= mu_min))
    throw Error("LevenbergMarquardtOptions.mu_min/mu_max: need 0 <= min <= max");
}

LevenbergMarquardtLaw::LevenbergMarquardtLaw(const LevenbergMarquardtOptions& options)
    : options_(options), mu_(options.mu_initial) {
  options_.validate();
}

void LevenbergMarquardtLaw::reset() {
  mu_ = options_.mu_initial;
  previous_cost_ = -1;
}

Vector6d LevenbergMarquardtLaw::dampedStep(const Matrix6d& H, const Vector6d& g, double mu,
                                           const std::array<bool, 6>& mask) const {
  int idx[6], n = 0;
  for (int i = 0; i < 6; ++i)
    if (mask[i]) idx[n++] = i;
  Vector6d delta = Vector6d::Zero();
  if (n == 0) return delta;
  // A step that cannot be solved for is NaN, not zero: a zero step would read as convergence, while NaN
  // makes the loop stop with a numerical failure.
  const Vector6d failed = Vector6d::Constant(std::numeric_limits<double>::quiet_NaN());
  // Fixed-size 6x6 storage with the masked block in its top-left corner: no allocation.
  Matrix6d A = Matrix6d::Identity();
  Vector6d b = Vector6d::Zero();
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < n; ++c) A(r, c) = H(idx[r], idx[c]);
    A(r, r) += mu * H(idx[r], idx[r]);
    b(r) = -g(idx[r]);
  }
  // Jacobi scaling: translations (m) and rotations (rad) differ by the lever arm, orders of magnitude.
  Vector6d s = Vector6d::Ones();
  for (int r = 0; r < n; ++r) {
    if (!(A(r, r) > 0)) return failed;
    s(r) = 1.0 / std::sqrt(A(r, r));
  }
  const Matrix6d As = s.asDiagonal() * A * s.asDiagonal();
  Eigen::LDLT<Matrix6d> ldlt(As);
  if (ldlt.info() != Eigen::Success || !(ldlt.rcond() > 1e-12)) return failed;
  const Vector6d x = s.asDiagonal() * ldlt.solve(s.asDiagonal() * b);
  if (!x.allFinite()) return failed;
  for (int r = 0; r < n; ++r) delta(idx[r]) = x(r);
  return delta;
}

Vector6d LevenbergMarquardtLaw::step(const Matrix6d& H, const Vector6d& g, double cost,
                                     const std::array<bool, 6>& mask) {
  if (previous_cost_ >= 0) {
    if (cost < previous_cost_)
      mu_ = std::max(options_.mu_min, mu_ * options_.mu_decrease);
    else if (cost > previous_cost_ * (1 + options_.increase_tolerance))
      mu_ = std::min(options_.mu_max, mu_ * options_.mu_increase);
  }
  previous_cost_ = cost;
  return dampedStep(H, g, mu_, mask);
}

}  // namespace semvs
