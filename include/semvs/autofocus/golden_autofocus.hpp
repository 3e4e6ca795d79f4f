#pragma once
// Golden-section search of the sharpness peak over a bracket scaled by the depth of field. Each frame
// shrinks the bracket by 0.618; it stops when the bracket is narrower than `tolerance_dof` DOF. It assumes
// a unimodal sharpness curve over the bracket, which holds for a planar sample (docs/physics.md), and reuses one
// interior point per step so that it needs one frame per reduction (Kiefer).

#include "semvs/autofocus/focus_probe.hpp"
#include "semvs/autofocus/focus_scale.hpp"

namespace semvs {

struct GoldenOptions {
  FocusScale scale;
  double half_range_dof = 12;  // bracket = current WD +- this many DOF (the targets start within +-10 DOF)
  double tolerance_dof = 0.5;  // stop when the bracket is narrower than this many DOF
  FocusProbeOptions probe;
  void validate() const;
};

AutofocusResult goldenAutofocus(Microscope& microscope, const GoldenOptions& options = {});

}  // namespace semvs
