#pragma once
// The closed-loop focus law of Cui, Marturi et al. (ISOT 2015; docs/references.md), discretised per frame:
//   eps(W) = alpha exp(-beta G(W)) - gamma,   dW/dt = -lambda J_eps^-1 eps,   J_eps = -(eps + gamma) beta J_G
// so each frame moves the working distance by  dW = lambda (1 - exp(beta (G - G*))) / (beta J_G),  with
// G* = ln(alpha / gamma) / beta the level eps vanishes at (alpha cancels). J_G = dG/dW is estimated by the
// secant through the last two frames. Because the sharpness maximum is not known (and changes with the
// sample), G* is set a margin above the sharpest frame seen so far: eps never reaches zero and the law keeps
// climbing the curve, with steps that grow where the curve is flat. Safeguards that the law needs on a
// noisy, symmetric curve: beta normalises G by its first value; every step is limited to a trust length
// (DOF-scaled) that shrinks whenever the law reverses direction (it stepped over the peak), the next step
// then taken from the sharpest frame; a step is at least `min_step_dof` DOF so that the secant stays
// measurable. Converged when the trust length falls below `tolerance_dof` DOF; the estimate is the sharpest
// frame's working distance, or with `polish` the vertex of a log-quadratic fitted to the frames around it.

#include "semvs/autofocus/focus_probe.hpp"
#include "semvs/autofocus/focus_scale.hpp"

namespace semvs {

struct ServoOptions {
  FocusScale scale;
  double lambda = 1.0;          // gain of the law (per frame)
  double beta_scale = 1.0;      // beta = beta_scale / G(first frame)
  double target_margin = 0.5;   // G* = (1 + margin) * best G so far, in units of G / beta_scale
  double first_step_dof = 2.0;  // the first frame gives no J_G: probe this far (towards larger W)
  double max_step_dof = 4.0;    // initial trust length
  double min_step_dof = 0.5;    // smallest step (keeps the secant above the noise of the flat top)
  double trust_shrink = 0.5;    // trust length factor at each reversal
  double tolerance_dof = 0.2;   // converged when the trust length is below this
  bool polish = true;  // final estimate: log-quadratic vertex of the frames near the best (no extra frame)
  double polish_window_dof = 2.5;  // ... those within this many DOF of the sharpest frame
  // G: normalized variance by default, not the gradient energy of Cui, Marturi et al.: at scan speed 2 the
  // gradient energy of the noise (about sigma_n^2) buries the texture's beyond a few DOF of defocus.
  FocusProbeOptions probe{SharpnessMeasure::kNormalizedVariance, {}, 12, focusSearchFrameCheck(), 2};
  void validate() const;
};

AutofocusResult servoAutofocus(Microscope& microscope, const ServoOptions& options = {});

}  // namespace semvs
