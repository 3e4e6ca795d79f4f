#include "semvs/autofocus/focus_error_stats.hpp"

#include <algorithm>
#include <cmath>

namespace semvs {

void FocusErrorStats::add(double e) {
  ++n_;
  sum_ += e;
  sum2_ += e * e;
  max_abs_ = std::max(max_abs_, std::abs(e));
  if (dof_ > 0 && std::abs(e) <= 0.5 * dof_) ++in_;
}

double FocusErrorStats::mean() const {
  return n_ ? sum_ / n_ : 0.0;
}

double FocusErrorStats::stddev() const {
  if (!n_) return 0.0;
  const double m = mean();
  return std::sqrt(std::max(0.0, sum2_ / n_ - m * m));
}

double FocusErrorStats::inDofFraction() const {
  return n_ && dof_ > 0 ? static_cast<double>(in_) / n_ : 0.0;
}

}  // namespace semvs
