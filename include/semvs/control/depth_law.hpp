#pragma once
// Depth from sharpness (Cui & Marchand, docs/references.md). Under parallel projection the photometric
// feature does not see vz, so the hybrid law takes depth from defocus.
//
// sharpnessDepthRate: Cui & Marchand's law on the gradient energy,
//   d(cZ)/dt = -lambda L_G^-1 (G - G*),  L_G = dG/dsigma * dsigma/dcZ = -dG/dsigma * dsigma/df  (f = W - cZ).
// It is only usable where L_G is well away from 0 and its sign is known: G is even in f, so near focus
// L_G vanishes and on the wrong side of focus the law runs to the mirror depth. Its sign comes from f.
//
// focusDepthRate: the law the hybrid servo runs. The focus wobble (features/defocus.hpp) turns the same G
// and dG/dsigma into a signed focus error f^ (G(W+d) - G(W-d) divided by dG/d(sigma^2) and the beam model's
// d(sigma^2)) whose zero is unique, so
//   d(cZ)/dt = lambda (f^ - f^*),
// with f^* measured the same way on the desired images: no mirror solution (docs/servo.md).

namespace semvs {

struct SharpnessDepthInput {
  double G = 0, G_star = 0;  // gradient energy of the current and desired images
  double dG_dsigma = 0;      // at the current image's blur (features/defocus.hpp)
  double dsigma_df = 0;      // beam model at the current focus error f (its sign is the side of focus)
};

// d(cZ)/dt in m/s for gain lambda (1/s). Returns 0 when |L_G| is below min_abs_LG (ill-conditioned).
double sharpnessDepthRate(const SharpnessDepthInput& in, double lambda, double min_abs_LG = 0);

// d(cZ)/dt in m/s from the signed focus errors (metres) of the current and desired images.
inline double focusDepthRate(double focus_error, double desired_focus_error, double lambda) {
  return lambda * (focus_error - desired_focus_error);
}

}  // namespace semvs
