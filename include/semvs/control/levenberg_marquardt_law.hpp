#pragma once
// The Levenberg-Marquardt photometric law of Collewet and Marchand (2011): from the normal equations of the
// photometric error (H = J^T J, g = J^T e, cost e^T e) the step that cancels e to first order,
//   delta = -(H + mu diag(H))^-1 g,
// restricted to the degrees of freedom in `mask` (the others get 0), and the velocity v = (gain / T) delta
// for a loop of period T. The damping mu follows the usual schedule: it shrinks while the cost decreases
// (towards Gauss-Newton near the goal, where the quadratic model holds) and grows when the cost rises.

#include "semvs/control/eye_to_hand.hpp"

#include <array>

namespace semvs {

struct LevenbergMarquardtOptions {
  double mu_initial = 0.01;  // Collewet and Marchand's (and ViSP's example's) starting damping
  double mu_decrease = 0.5;  // mu *= this when the cost decreased
  double mu_increase = 4.0;  // mu *= this when the cost increased
  double mu_min = 1e-5;
  double mu_max = 10.0;
  // The cost counts as risen only above (1 + this) times the previous one: with image noise the cost
  // fluctuates by ~sqrt(2/N) from frame to frame, which must not drive mu up.
  double increase_tolerance = 0.01;
  void validate() const;  // throws semvs::Error naming the bad field
};

class LevenbergMarquardtLaw {
 public:
  explicit LevenbergMarquardtLaw(const LevenbergMarquardtOptions& options = {});

  // The damped step for the masked DoFs. `cost` is e^T e of this iteration, used for the mu schedule
  // (the first call after reset() only records it). Returns zeros if the masked system is singular.
  Vector6d step(const Matrix6d& H, const Vector6d& g, double cost, const std::array<bool, 6>& mask);
  // Same without touching mu (for evaluating a step).
  Vector6d dampedStep(const Matrix6d& H, const Vector6d& g, double mu, const std::array<bool, 6>& mask) const;

  void reset();  // back to mu_initial, no previous cost
  double mu() const { return mu_; }

 private:
  LevenbergMarquardtOptions options_;
  double mu_;
  double previous_cost_ = -1;
};

}  // namespace semvs
