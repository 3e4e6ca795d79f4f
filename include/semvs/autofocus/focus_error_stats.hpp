#pragma once
// Summary of a dynamic-autofocus run against ground truth (a simulator's, or a stage's encoders): mean,
// standard deviation and largest magnitude of the focus error, and the fraction of frames inside the depth
// of field (|error| <= DOF / 2).

#include <cstddef>

namespace semvs {

class FocusErrorStats {
 public:
  explicit FocusErrorStats(double depth_of_field = 0) : dof_(depth_of_field) {}
  void add(double error);  // metres
  size_t count() const { return n_; }
  double mean() const;
  double stddev() const;  // population standard deviation
  double maxAbs() const { return max_abs_; }
  double inDofFraction() const;  // 0 if no DOF was given or no sample

 private:
  double dof_;
  size_t n_ = 0, in_ = 0;
  double sum_ = 0, sum2_ = 0, max_abs_ = 0;
};

}  // namespace semvs
