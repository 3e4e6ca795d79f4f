#include "semvs/tracking/positions_velocity.hpp"

#include <Eigen/QR>

#include <algorithm>
#include <cmath>
#include <limits>

namespace semvs {

Eigen::Vector2d smoothPathVelocity(const PositionTrack& track, int j, int first, int last) {
  std::vector<double> t;
  std::vector<Eigen::Vector2d> p;
  for (int i = first; i <= last; ++i)
    if (std::isfinite(track.positions[i].x()))
      t.push_back(track.mids[i] - track.mids[j]), p.push_back(track.positions[i] - track.positions[j]);
  const int n = static_cast<int>(t.size());
  if (n < 3) return Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
  const int degree = std::min(3, n - 2);
  Eigen::MatrixXd A(n, degree + 1), b(n, 2);
  for (int i = 0; i < n; ++i) {
    for (int d = 0; d <= degree; ++d) A(i, d) = std::pow(t[i], d);
    b.row(i) = p[i].transpose();
  }
  return A.colPivHouseholderQr().solve(b).row(1).transpose();
}

namespace {

// The least-squares steps q(tau) = c0 + c1 tau + c2 tau^2 (rows of c) through the positions of `used`
// relative to frame j's, less `lag` (per frame from frame lag_from on: how far the ramps left it behind the
// steps).
Eigen::MatrixXd fitSteps(const PositionTrack& track, int j, const std::vector<int>& used, int degree,
                         const std::vector<Eigen::Vector2d>& lag, int lag_from) {
  const int n = static_cast<int>(used.size());
  const auto& mid = track.mids;
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(n, degree + 1), b(n, 2);
  for (int r = 0; r < n; ++r) {
    const int i = used[r], lo = std::min(i, j), hi = std::max(i, j);
    const double sign = i > j ? 1.0 : -1.0;
    for (int l = lo; l <= hi; ++l) {
      if (l == 0 && track.first_at_rest) continue;
      // The part of [mid_lo, mid_hi] during which step l held.
      const double from = l == lo ? mid[lo] : track.starts[l], to = l == hi ? mid[hi] : track.starts[l + 1];
      for (int d = 0; d <= degree; ++d) A(r, d) += sign * (to - from) * std::pow(mid[l] - mid[j], d);
    }
    b.row(r) = (track.positions[i] - track.positions[j] + lag[i - lag_from] - lag[j - lag_from]).transpose();
  }
  return A.colPivHouseholderQr().solve(b);
}

}  // namespace

Eigen::Vector2d stepVelocity(const PositionTrack& track, int j, int first, int last) {
  std::vector<int> used;
  for (int i = first; i <= last; ++i)
    if (i != j && std::isfinite(track.positions[i].x())) used.push_back(i);
  const int n = static_cast<int>(used.size());
  if (n < 2) return Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
  const int degree = std::min(2, n - 1);
  const int lo = std::min(first, j), hi = std::max(last, j);
  std::vector<Eigen::Vector2d> lag(hi - lo + 1, Eigen::Vector2d::Zero());  // the window's frames only
  Eigen::MatrixXd c = fitSteps(track, j, used, degree, lag, lo);
  if (!(track.max_acceleration > 0)) return c.row(0).transpose();
  auto step = [&](int l) -> Eigen::Vector2d {
    if (l == 0 && track.first_at_rest) return Eigen::Vector2d::Zero();
    Eigen::Vector2d v = Eigen::Vector2d::Zero();
    for (int d = 0; d < c.rows(); ++d) v += c.row(d).transpose() * std::pow(track.mids[l] - track.mids[j], d);
    return v;
  };
  for (int pass = 0; pass < 2; ++pass) {
    // Relative to frame lo: the steps at the scan starts after mid_lo, each ramp's lag summed.
    for (int m = lo + 1; m <= hi; ++m) {
      const Eigen::Vector2d dv = step(m) - step(m - 1);
      lag[m - lo] = lag[m - 1 - lo] + dv * dv.norm() / (2 * track.max_acceleration);
    }
    c = fitSteps(track, j, used, degree, lag, lo);
  }
  return c.row(0).transpose();
}

}  // namespace semvs
