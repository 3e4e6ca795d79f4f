#include "semvs/autofocus/sweep_autofocus.hpp"

#include <cmath>

namespace semvs {

void SweepOptions::validate() const {
  if (passes.empty()) throw Error("SweepOptions.passes must not be empty");
  for (const SweepPass& p : passes) {
    if (!(p.step > 0) || !std::isfinite(p.step))
      throw Error("SweepOptions.passes: step must be > 0 (metres)");
    if (!(p.span >= p.step) || !std::isfinite(p.span))
      throw Error("SweepOptions.passes: span must be >= step (metres)");
  }
  probe.validate();
}

AutofocusResult sweepAutofocus(Microscope& microscope, const SweepOptions& options) {
  options.validate();
  FocusProbe probe(microscope, options.probe);
  double centre = microscope.workingDistance();
  bool at_edge = false;
  for (size_t k = 0; k < options.passes.size(); ++k) {
    const SweepPass& pass = options.passes[k];
    const int n = static_cast<int>(std::lround(pass.span / pass.step)) + 1;
    double best_wd = centre, best_s = -1;
    int best_i = 0;
    for (int i = 0; i < n; ++i) {
      if (!probe.budgetLeft())
        return probe.finish(best_s >= 0 ? best_wd : centre, AutofocusStop::kFrameBudget, false);
      const double wd = probe.clamp(centre - 0.5 * pass.span + i * pass.step);
      double s = 0;
      const Status st = probe.measureAt(wd, &s);
      if (!st) return probe.fail(st);
      if (s > best_s) best_s = s, best_wd = wd, best_i = i;
      probe.setEstimate(best_wd);
    }
    // A peak on the first pass's edge means the focus is probably outside the span.
    if (k == 0) at_edge = best_i == 0 || best_i == n - 1;
    centre = best_wd;
  }
  return probe.finish(centre, AutofocusStop::kFinished, !at_edge);
}

}  // namespace semvs
