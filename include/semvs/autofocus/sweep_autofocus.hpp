#pragma once
// The baseline: the sweep common SEM tools do (docs/physics.md, static anchors). Each pass scans a span of
// working distances centred on the previous pass's sharpest one at a fixed step; the default two passes,
// 50 um at 5 um then 10 um at 1 um, take 11 + 11 = 22 frames. Its span does not scale with the DOF: a
// sample further than half the first span away is not found (converged = false, peak at the span's edge).

#include "semvs/autofocus/focus_probe.hpp"

#include <vector>

namespace semvs {

struct SweepPass {
  double span = 0;  // metres, the full width scanned
  double step = 0;  // metres between frames
};

struct SweepOptions {
  std::vector<SweepPass> passes{{50e-6, 5e-6}, {10e-6, 1e-6}};
  // Measure, region, frame budget. The baseline scans at the microscope's speed, as the tools it stands for
  // do: no scan speed from the sample.
  FocusProbeOptions probe = baselineProbe();
  void validate() const;

 private:
  static FocusProbeOptions baselineProbe() {
    FocusProbeOptions p;
    p.adapt_scan_speed = false;
    return p;
  }
};

// Starts from the microscope's current working distance.
AutofocusResult sweepAutofocus(Microscope& microscope, const SweepOptions& options = {});

}  // namespace semvs
