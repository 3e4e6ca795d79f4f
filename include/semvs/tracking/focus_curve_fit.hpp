#pragma once
// The focus curve of Cui & Marchand ("Visual tracking and pose estimation in SEM"): the sharpness G of the
// sample as a rational function of the focus coordinate x (the working distance of a focus sweep, or the
// sample's depth),
//   G(x) = (p0 + p1 x + p2 x^2) / (q0 + q1 x + x^2),
// a bell on a floor (G -> p2 far from focus: the frame noise's own sharpness). It is the observation model of
// the depth particle filter (particle_filter_depth.hpp).
//
// The fit works in normalised coordinates u = (x - centre) / scale and g = G / g_scale (centre and scale
// the mean and half range of the samples' x, g_scale their largest |G|): in metres the monic denominator
// would mix 1e-10 with 1, and the normal equations would lose every digit. It starts from the linearised
// least squares G (q0 + q1 u + u^2) = p0 + p1 u + p2 u^2 (linear in the five unknowns), then minimises
// the true residual G - N/D by Levenberg-Marquardt. The curve is kept in those coordinates; p() and q()
// give the coefficients in x for reporting.

#include <array>
#include <string>
#include <vector>

namespace semvs {

// G(x) of one fit. Default-constructed it is flat (G = 0 everywhere).
struct FocusCurve {
  double centre = 0;                 // x of u = 0
  double scale = 1;                  // x units per u
  double g_scale = 1;                // G units per g
  std::array<double, 3> a{0, 0, 0};  // numerator in u: a0 + a1 u + a2 u^2
  std::array<double, 2> b{1, 0};     // denominator in u: b0 + b1 u + u^2 (positive: b0 > b1^2 / 4)

  double evaluate(double x) const;
  double derivative(double x) const;  // dG/dx
  // The coefficients in x (the model as written above): p0, p1, p2 and q0, q1.
  std::array<double, 3> p() const;
  std::array<double, 2> q() const;
  // Builds the curve of given coefficients in x (tests, and curves known from elsewhere).
  static FocusCurve fromCoefficients(const std::array<double, 3>& p, const std::array<double, 2>& q);
};

struct FocusCurveFitOptions {
  int max_iterations = 100;           // Levenberg-Marquardt iterations
  double relative_tolerance = 1e-12;  // stop when the residual sum of squares improves less than this
  int min_samples = 6;                // five unknowns and one degree of freedom for the rms
  // The peak must rise above the curve at both ends of the range by this many residual stds: a bump the
  // rational curve finds in noise, or a peak at the edge of the sweep, is not a focus.
  double min_prominence_sigma = 5;
  void validate() const;  // throws semvs::Error naming the bad field
};

struct FocusCurveFit {
  FocusCurve curve;
  int samples = 0;
  int iterations = 0;
  double rms = 0;         // of G - curve(x) over the samples, G units (the residual sum over n, square root)
  double sigma = 0;       // residual std with n - 5 degrees of freedom, G units
  double peak = 0;        // x of the curve's maximum (inside the samples' range)
  double peak_value = 0;  // G at the peak
  double curvature = 0;   // d2G/dx2 at the peak (negative), G units per x unit squared
  double peak_std = 0;    // std of `peak` from the fit's covariance (sigma^2 (J^T J)^-1), x units
  // Parameter std of p0, p1, p2, q0, q1 (in x) from the same covariance.
  std::array<double, 5> coefficient_std{0, 0, 0, 0, 0};
  std::string summary() const;  // "rms 3.1 (0.2 % of peak), peak x = 5.0000e-03 +- 1.1e-07, ..."
};

// Fits G(x) to the samples (x need not be sorted). Throws semvs::Error, one line naming what is wrong, when
// the data cannot give a curve: sizes differ, fewer than options.min_samples samples, a non-finite value,
// all x equal, a fit whose denominator has a real root (a pole, not a bell), a curve without a maximum
// strictly inside the samples' range (a sweep that does not cross focus), or a maximum that does not rise
// options.min_prominence_sigma residual stds above both ends of the range.
FocusCurveFit fitFocusCurve(const std::vector<double>& x, const std::vector<double>& g,
                            const FocusCurveFitOptions& options = {});

}  // namespace semvs
