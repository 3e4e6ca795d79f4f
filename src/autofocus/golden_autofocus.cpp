#include "semvs/autofocus/golden_autofocus.hpp"

#include <cmath>

namespace semvs {

void GoldenOptions::validate() const {
  scale.validate();
  if (!(half_range_dof > 0)) throw Error("GoldenOptions.half_range_dof must be > 0");
  if (!(tolerance_dof > 0) || tolerance_dof >= 2 * half_range_dof)
    throw Error("GoldenOptions.tolerance_dof must be > 0 and below the bracket width");
  probe.validate();
}

AutofocusResult goldenAutofocus(Microscope& microscope, const GoldenOptions& options) {
  options.validate();
  const double dof = options.scale.resolve(microscope);
  FocusProbe probe(microscope, options.probe);
  const double w0 = microscope.workingDistance();
  double a = probe.clamp(w0 - options.half_range_dof * dof);
  double b = probe.clamp(w0 + options.half_range_dof * dof);
  const double r = 0.5 * (std::sqrt(5.0) - 1.0);  // 0.618...
  double x1 = b - r * (b - a), x2 = a + r * (b - a);
  double f1 = 0, f2 = 0;
  Status st = probe.measureAt(x1, &f1);
  if (!st) return probe.fail(st);
  st = probe.measureAt(x2, &f2);
  if (!st) return probe.fail(st);
  while (b - a > options.tolerance_dof * dof) {
    if (!probe.budgetLeft())
      return probe.finish(probe.best().working_distance, AutofocusStop::kFrameBudget, false);
    // Keep the sharper interior point; the peak lies on its side.
    if (f1 >= f2) {
      b = x2, x2 = x1, f2 = f1;
      x1 = b - r * (b - a);
      st = probe.measureAt(x1, &f1);
    } else {
      a = x1, x1 = x2, f1 = f2;
      x2 = a + r * (b - a);
      st = probe.measureAt(x2, &f2);
    }
    if (!st) return probe.fail(st);
    probe.setEstimate(0.5 * (a + b));
  }
  return probe.finish(0.5 * (a + b), AutofocusStop::kConverged, true);
}

}  // namespace semvs
