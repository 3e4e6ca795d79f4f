#include "semvs/autofocus/servo_autofocus.hpp"

#include "semvs/autofocus/fit_autofocus.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

namespace semvs {
namespace {

// The sharpest frame's working distance, or (polish) the vertex of the log-quadratic fitted to the frames
// within `window` of it, kept inside them: no extra frame, only a better use of the frames the law took.
// The window reaches the flanks on purpose: the top of the curve is flat and noisy (see fit_autofocus.hpp).
double polish(const FocusProbe& probe, bool enabled, double window) {
  const FocusSample& best = probe.best();
  if (!enabled) return best.working_distance;
  // The frames within the window, and in any case the nearest frame on each side of the sharpest one.
  const FocusSample *lo = nullptr, *hi = nullptr;
  for (const FocusSample& s : probe.trace()) {
    if (s.working_distance < best.working_distance && (!lo || s.working_distance > lo->working_distance))
      lo = &s;
    if (s.working_distance > best.working_distance && (!hi || s.working_distance < hi->working_distance))
      hi = &s;
  }
  std::vector<double> x, y;
  const bool below = lo != nullptr, above = hi != nullptr;
  for (const FocusSample& s : probe.trace())
    if (std::abs(s.working_distance - best.working_distance) <= window || &s == lo || &s == hi)
      x.push_back(s.working_distance), y.push_back(s.sharpness);
  double v = best.working_distance;
  if (!below || !above || !logQuadraticVertex(x, y, &v)) return best.working_distance;
  return std::min(std::max(v, *std::min_element(x.begin(), x.end())), *std::max_element(x.begin(), x.end()));
}

}  // namespace

void ServoOptions::validate() const {
  scale.validate();
  if (!(lambda > 0)) throw Error("ServoOptions.lambda must be > 0");
  if (!(beta_scale > 0)) throw Error("ServoOptions.beta_scale must be > 0");
  if (!(target_margin > 0)) throw Error("ServoOptions.target_margin must be > 0 (G* above the best G)");
  if (!(first_step_dof > 0)) throw Error("ServoOptions.first_step_dof must be > 0");
  if (!(min_step_dof > 0) || !(max_step_dof >= min_step_dof))
    throw Error("ServoOptions: need 0 < min_step_dof <= max_step_dof");
  if (!(tolerance_dof > 0)) throw Error("ServoOptions.tolerance_dof must be > 0");
  if (!(trust_shrink > 0 && trust_shrink < 1)) throw Error("ServoOptions.trust_shrink must be in (0, 1)");
  probe.validate();
}

AutofocusResult servoAutofocus(Microscope& microscope, const ServoOptions& options) {
  options.validate();
  const double dof = options.scale.resolve(microscope);
  FocusProbe probe(microscope, options.probe);

  double w_prev = microscope.workingDistance(), g_prev = 0;
  Status st = probe.measureAt(w_prev, &g_prev);
  if (!st) return probe.fail(st);
  w_prev = probe.trace().back().working_distance;
  if (!(g_prev > 0)) {
    return probe.finish(w_prev, AutofocusStop::kNumericalFailure, false);
  }
  const double beta = options.beta_scale / g_prev;
  double trust = options.max_step_dof * dof;
  const double min_step = options.min_step_dof * dof;
  double step = options.first_step_dof * dof;  // J_G is unknown before two frames: probe
  double w = probe.clamp(w_prev + step);
  if (w == w_prev) w = probe.clamp(w_prev - step), step = w - w_prev;

  while (probe.budgetLeft()) {
    double g = 0;
    st = probe.measureAt(w, &g);
    if (!st) return probe.fail(st);
    w = probe.trace().back().working_distance;
    const double dw = w - w_prev;
    if (dw == 0) break;                    // pinned at a limit
    const double j_g = (g - g_prev) / dw;  // secant estimate of J_G = dG/dW
    // The law, with G* a margin above the best frame (eps > 0 throughout): alpha cancels in J_eps^-1 eps.
    const double g_star = probe.best().sharpness * (1 + options.target_margin / options.beta_scale);
    const double alpha = 1.0, gamma = alpha * std::exp(-beta * g_star);
    const double eps = alpha * std::exp(-beta * g) - gamma;
    const double j_eps = -(eps + gamma) * beta * j_g;
    double next = std::abs(j_eps) > 0 ? -options.lambda * eps / j_eps : std::copysign(trust, step);
    if (!std::isfinite(next)) next = std::copysign(trust, step);
    // A reversal means the last step went over the peak: shrink the trust length, and take the next step
    // from the sharpest frame so far rather than from the worse side of the peak.
    const bool reversed = next * step < 0;
    if (reversed) trust *= options.trust_shrink;
    if (trust < options.tolerance_dof * dof) {
      const double est = polish(probe, options.polish, options.polish_window_dof * dof);
      probe.setEstimate(est);
      return probe.finish(est, AutofocusStop::kConverged, true);
    }
    next = std::copysign(std::min(std::max(std::abs(next), min_step), trust), next);
    if (reversed) {
      w_prev = probe.best().working_distance;
      g_prev = probe.best().sharpness;
    } else {
      w_prev = w;
      g_prev = g;
    }
    step = next;
    w = probe.clamp(w_prev + next);
    probe.setEstimate(probe.best().working_distance);
    if (w == w_prev) break;  // at a limit and pushed further out
  }
  const double est = polish(probe, options.polish, options.polish_window_dof * dof);
  return probe.finish(est, AutofocusStop::kFrameBudget, false);
}

}  // namespace semvs
