#pragma once
// Model-fit autofocus after Rudnaya: a quadratic fitted to log-sharpness (a Gaussian sharpness curve) over
// three or more frames gives the peak in closed form. A single frame cannot tell on which side of focus the
// sample is (the curve is symmetric), and the Gaussian is a good model only near the peak, so the method
//   1. brackets: frames at W0 and W0 +- h (h = `bracket_step_dof` DOF), then steps outward from the
//      sharpest end by growing steps until the sharpest frame has a less sharp frame on each side;
//   2. fits the log-quadratic to the sharpest frame and its neighbours and moves to the vertex;
//   3. refines: frames at the estimate +- r (r starts at `refine_step_dof` DOF and shrinks by
//      `refine_shrink` each round), refits on the frames within max(2 r, `min_window_dof` DOF) of the
//      estimate, until the vertex moves less than `tolerance_dof` DOF. The offsets stay on the flanks of the
//      curve on purpose: the top is flat (within the DOF the blur is below a pixel, and flatter still for a
//      sample without pixel-scale detail), so the peak's position is in the flanks' symmetry, not in the
//      top's noise.
// The vertex is kept inside the bracketing frames (the fit only interpolates).

#include "semvs/autofocus/focus_probe.hpp"
#include "semvs/autofocus/focus_scale.hpp"

namespace semvs {

struct FitOptions {
  FocusScale scale;
  double bracket_step_dof = 3.0;  // first probe offset
  double bracket_growth = 1.6;    // each outward bracketing step is this much longer than the previous
  double max_range_dof = 16;      // do not search further than this from the start
  double refine_step_dof = 1.0;   // first refinement offset
  double refine_shrink = 0.7;     // refinement offset factor per round
  double min_window_dof = 2.5;    // the refit uses the frames within max(2 r, this) of the estimate
  double tolerance_dof = 0.1;     // converged when the vertex moves less than this
  int max_refinements = 3;
  FocusProbeOptions probe{SharpnessMeasure::kNormalizedVariance, {}, 12, focusSearchFrameCheck(), 2};
  void validate() const;
};

AutofocusResult fitAutofocus(Microscope& microscope, const FitOptions& options = {});

// The vertex of the quadratic fitted by least squares to (x, log y); false if the fit is degenerate or
// opens upwards. Exposed for tests.
bool logQuadraticVertex(const std::vector<double>& x, const std::vector<double>& y, double* vertex);

}  // namespace semvs
