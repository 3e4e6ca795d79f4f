#include "semvs/tracking/focus_curve_fit.hpp"

#include "semvs/core/status.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace semvs {
namespace {

using Vec5 = Eigen::Matrix<double, 5, 1>;
using Mat5 = Eigen::Matrix<double, 5, 5>;

// Parameters in normalised coordinates: a0, a1, a2, b0, b1.
Vec5 packed(const FocusCurve& c) {
  Vec5 t;
  t << c.a[0], c.a[1], c.a[2], c.b[0], c.b[1];
  return t;
}

void unpack(const Vec5& t, FocusCurve* c) {
  c->a = {t(0), t(1), t(2)};
  c->b = {t(3), t(4)};
}

// A denominator u^2 + b1 u + b0 without a real root: the curve has no pole anywhere.
bool positiveDenominator(double b0, double b1) {
  return b0 - 0.25 * b1 * b1 > 0;
}

double numeratorU(const FocusCurve& c, double u) {
  return c.a[0] + u * (c.a[1] + u * c.a[2]);
}
double denominatorU(const FocusCurve& c, double u) {
  return c.b[0] + u * (c.b[1] + u);
}

struct Samples {
  std::vector<double> u, g;  // normalised
};

double residualSumOfSquares(const FocusCurve& c, const Samples& s) {
  double sum = 0;
  for (size_t i = 0; i < s.u.size(); ++i) {
    const double r = numeratorU(c, s.u[i]) / denominatorU(c, s.u[i]) - s.g[i];
    sum += r * r;
  }
  return sum;
}

// J^T J and J^T r of the residual N/D - g in the five normalised parameters.
void normalEquations(const FocusCurve& c, const Samples& s, Mat5* jtj, Vec5* jtr) {
  jtj->setZero();
  jtr->setZero();
  for (size_t i = 0; i < s.u.size(); ++i) {
    const double u = s.u[i];
    const double d = denominatorU(c, u);
    const double n = numeratorU(c, u);
    const double r = n / d - s.g[i];
    Vec5 j;
    j << 1 / d, u / d, u * u / d, -n / (d * d), -n * u / (d * d);
    *jtj += j * j.transpose();
    *jtr += j * r;
  }
}

// G (b0 + b1 u + u^2) = a0 + a1 u + a2 u^2, linear in (a, b): the start of the fit.
bool linearisedStart(const Samples& s, FocusCurve* c) {
  const int n = static_cast<int>(s.u.size());
  Eigen::MatrixXd A(n, 5);
  Eigen::VectorXd rhs(n);
  for (int i = 0; i < n; ++i) {
    const double u = s.u[i], g = s.g[i];
    A.row(i) << 1, u, u * u, -g, -g * u;
    rhs(i) = g * u * u;
  }
  const Vec5 t = A.colPivHouseholderQr().solve(rhs);
  if (!t.allFinite() || !positiveDenominator(t(3), t(4))) return false;
  unpack(t, c);
  return true;
}

// A start when the linearised solve gives a pole (heavily noisy data): a bell of the samples' half width at
// their sharpest sample, the numerator fitted linearly under that denominator.
void bellStart(const Samples& s, FocusCurve* c) {
  const size_t best = static_cast<size_t>(std::max_element(s.g.begin(), s.g.end()) - s.g.begin());
  const double u_peak = s.u[best];
  const double w2 = 0.25;  // half width 0.5 in u: a quarter of the range
  c->b = {u_peak * u_peak + w2, -2 * u_peak};
  const int n = static_cast<int>(s.u.size());
  Eigen::MatrixXd A(n, 3);
  Eigen::VectorXd rhs(n);
  for (int i = 0; i < n; ++i) {
    const double u = s.u[i];
    const double d = denominatorU(*c, u);
    A.row(i) << 1 / d, u / d, u * u / d;
    rhs(i) = s.g[i];
  }
  const Eigen::Vector3d a = A.colPivHouseholderQr().solve(rhs);
  c->a = {a(0), a(1), a(2)};
}

int levenbergMarquardt(const Samples& s, const FocusCurveFitOptions& o, FocusCurve* c) {
  double lambda = 1e-3;
  double rss = residualSumOfSquares(*c, s);
  int it = 0;
  for (; it < o.max_iterations; ++it) {
    Mat5 jtj;
    Vec5 jtr;
    normalEquations(*c, s, &jtj, &jtr);
    bool improved = false;
    while (lambda < 1e12) {
      Mat5 a = jtj;
      a.diagonal() += lambda * jtj.diagonal().cwiseMax(1e-12);
      const Vec5 step = a.ldlt().solve(-jtr);
      FocusCurve trial = *c;
      unpack(packed(*c) + step, &trial);
      const double trial_rss = positiveDenominator(trial.b[0], trial.b[1])
                                   ? residualSumOfSquares(trial, s)
                                   : std::numeric_limits<double>::infinity();
      if (std::isfinite(trial_rss) && trial_rss <= rss) {
        const double gain = rss - trial_rss;
        *c = trial;
        lambda = std::max(lambda * 0.3, 1e-12);
        improved = gain > o.relative_tolerance * std::max(rss, 1e-300);
        rss = trial_rss;
        break;
      }
      lambda *= 10;
    }
    if (!improved) break;
  }
  return it;
}

// Stationary points of N/D: N' D - N D' = 0, a quadratic in u because the u^3 terms cancel (D is monic).
// Returns the u of the largest maximum strictly inside (lo, hi), or NaN.
double peakInside(const FocusCurve& c, double lo, double hi) {
  const double c2 = c.a[2] * c.b[1] - c.a[1];
  const double c1 = 2 * (c.a[2] * c.b[0] - c.a[0]);
  const double c0 = c.a[1] * c.b[0] - c.a[0] * c.b[1];
  double roots[2];
  int count = 0;
  if (std::abs(c2) < 1e-14 * (std::abs(c1) + std::abs(c0))) {
    if (c1 != 0) roots[count++] = -c0 / c1;
  } else {
    const double disc = c1 * c1 - 4 * c2 * c0;
    if (disc >= 0) {
      // The numerically stable pair of roots.
      const double qr = -0.5 * (c1 + std::copysign(std::sqrt(disc), c1));
      roots[count++] = qr / c2;
      if (qr != 0) roots[count++] = c0 / qr;
    }
  }
  double best = std::numeric_limits<double>::quiet_NaN();
  double best_value = -std::numeric_limits<double>::infinity();
  for (int k = 0; k < count; ++k) {
    const double u = roots[k];
    if (!(u > lo && u < hi)) continue;
    const double d = denominatorU(c, u);
    const double second = (2 * c.a[2] * d - 2 * numeratorU(c, u)) / (d * d);  // (N'' D - N D'') / D^2
    const double value = numeratorU(c, u) / d;
    if (second < 0 && value > best_value) {
      best = u;
      best_value = value;
    }
  }
  return best;
}

// d(p0, p1, p2, q0, q1)/d(a0, a1, a2, b0, b1): the change of coordinates is linear in the parameters.
Mat5 coefficientJacobian(const FocusCurve& c) {
  const double s = c.scale, x0 = c.centre, k = c.g_scale;
  Mat5 m = Mat5::Zero();
  m(0, 0) = k * s * s;
  m(0, 1) = -k * s * x0;
  m(0, 2) = k * x0 * x0;
  m(1, 1) = k * s;
  m(1, 2) = -2 * k * x0;
  m(2, 2) = k;
  m(3, 3) = s * s;
  m(3, 4) = -s * x0;
  m(4, 4) = s;
  return m;
}

// The median of the non-zero gaps between the sorted positions (repeated positions are one).
double medianSpacing(std::vector<double> x) {
  std::sort(x.begin(), x.end());
  std::vector<double> gaps;
  for (size_t i = 1; i < x.size(); ++i)
    if (x[i] > x[i - 1]) gaps.push_back(x[i] - x[i - 1]);
  std::nth_element(gaps.begin(), gaps.begin() + gaps.size() / 2, gaps.end());
  return gaps[gaps.size() / 2];
}

std::string fmt(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

}  // namespace

double FocusCurve::evaluate(double x) const {
  const double u = (x - centre) / scale;
  return g_scale * numeratorU(*this, u) / denominatorU(*this, u);
}

double FocusCurve::derivative(double x) const {
  const double u = (x - centre) / scale;
  const double n = numeratorU(*this, u), d = denominatorU(*this, u);
  const double dn = a[1] + 2 * a[2] * u, dd = b[1] + 2 * u;
  return g_scale * (dn * d - n * dd) / (d * d) / scale;
}

std::array<double, 3> FocusCurve::p() const {
  const Vec5 t = coefficientJacobian(*this) * packed(*this);
  return {t(0), t(1), t(2)};
}

std::array<double, 2> FocusCurve::q() const {
  const double s = scale, x0 = centre;
  // The monic denominator in x: x^2 + (b1 s - 2 x0) x + (b0 s^2 - b1 s x0 + x0^2).
  return {b[0] * s * s - b[1] * s * x0 + x0 * x0, b[1] * s - 2 * x0};
}

FocusCurve FocusCurve::fromCoefficients(const std::array<double, 3>& p, const std::array<double, 2>& q) {
  FocusCurve c;
  c.a = p;
  c.b = q;
  return c;
}

void FocusCurveFitOptions::validate() const {
  if (max_iterations < 1) throw Error("FocusCurveFitOptions.max_iterations: expected at least 1");
  if (!(relative_tolerance > 0 && relative_tolerance < 1))
    throw Error("FocusCurveFitOptions.relative_tolerance: expected in (0, 1)");
  if (min_samples < 6) throw Error("FocusCurveFitOptions.min_samples: expected at least 6 (five unknowns)");
  if (!(std::isfinite(min_prominence_sigma) && min_prominence_sigma >= 0))
    throw Error("FocusCurveFitOptions.min_prominence_sigma: expected finite and >= 0");
}

std::string FocusCurveFit::summary() const {
  return "rms " + fmt("%.4g", rms) + " (" + fmt("%.2f", 100 * rms / std::abs(peak_value)) +
         " % of peak), peak x = " + fmt("%.6e", peak) + " +- " + fmt("%.2g", peak_std) +
         ", G = " + fmt("%.4g", peak_value) + ", curvature " + fmt("%.4g", curvature) + ", " +
         std::to_string(samples) + " samples, " + std::to_string(iterations) + " iterations";
}

FocusCurveFit fitFocusCurve(const std::vector<double>& x, const std::vector<double>& g,
                            const FocusCurveFitOptions& options) {
  options.validate();
  if (x.size() != g.size())
    throw Error("fitFocusCurve: " + std::to_string(x.size()) + " positions for " + std::to_string(g.size()) +
                " sharpness values, expected as many");
  const int n = static_cast<int>(x.size());
  if (n < options.min_samples)
    throw Error("fitFocusCurve: " + std::to_string(n) + " samples, expected at least " +
                std::to_string(options.min_samples));
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(x[i]) || !std::isfinite(g[i]))
      throw Error("fitFocusCurve: sample " + std::to_string(i) + " is not finite, expected finite x and G");
  const auto [xmin_it, xmax_it] = std::minmax_element(x.begin(), x.end());
  const double xmin = *xmin_it, xmax = *xmax_it;
  if (!(xmax > xmin))
    throw Error("fitFocusCurve: every sample at x = " + fmt("%g", xmin) + ", expected a sweep");
  double gmax = 0;
  for (double v : g) gmax = std::max(gmax, std::abs(v));
  if (!(gmax > 0)) throw Error("fitFocusCurve: every sharpness value is 0, expected a focus curve");

  FocusCurveFit fit;
  FocusCurve& c = fit.curve;
  c.centre = 0.5 * (xmin + xmax);
  c.scale = 0.5 * (xmax - xmin);
  c.g_scale = gmax;
  Samples s;
  s.u.resize(n);
  s.g.resize(n);
  for (int i = 0; i < n; ++i) {
    s.u[i] = (x[i] - c.centre) / c.scale;
    s.g[i] = g[i] / gmax;
  }
  if (!linearisedStart(s, &c)) bellStart(s, &c);
  fit.iterations = levenbergMarquardt(s, options, &c);
  if (!positiveDenominator(c.b[0], c.b[1]))
    throw Error(
        "fitFocusCurve: the fitted denominator has a real root (a pole), expected a bell-shaped curve");

  const double rss = residualSumOfSquares(c, s);
  fit.samples = n;
  fit.rms = gmax * std::sqrt(rss / n);
  fit.sigma = gmax * std::sqrt(rss / std::max(1, n - 5));
  const double u_peak = peakInside(c, -1, 1);
  if (!std::isfinite(u_peak))
    throw Error("fitFocusCurve: no maximum of the fitted curve strictly inside x in [" + fmt("%.6g", xmin) +
                ", " + fmt("%.6g", xmax) + "], expected a sweep across focus");
  fit.peak = c.centre + c.scale * u_peak;
  fit.peak_value = c.evaluate(fit.peak);
  const double rise = fit.peak_value - std::max(c.evaluate(xmin), c.evaluate(xmax));
  if (!(rise >= options.min_prominence_sigma * fit.sigma))
    throw Error("fitFocusCurve: the maximum at x = " + fmt("%.6g", fit.peak) + " rises " +
                fmt("%.3g", fit.sigma > 0 ? rise / fit.sigma : 0.0) +
                " residual stds above the ends of the range, expected at least " +
                fmt("%g", options.min_prominence_sigma) + " (a sweep across focus)");
  const double d = denominatorU(c, u_peak);
  fit.curvature = gmax * (2 * c.a[2] * d - 2 * numeratorU(c, u_peak)) / (d * d) / (c.scale * c.scale);
  // The width of the top (where a parabola of that curvature has fallen by the rise): a top narrower than
  // the samples' spacing is a near pole between two samples, which the curve fits to noise.
  const double width = std::sqrt(2 * rise / std::abs(fit.curvature));
  const double spacing = medianSpacing(x);
  if (!(width >= spacing))
    throw Error("fitFocusCurve: the maximum at x = " + fmt("%.6g", fit.peak) + " is " + fmt("%.3g", width) +
                " wide, narrower than the samples' spacing " + fmt("%.3g", spacing) +
                ", expected a bell the sweep resolves");

  // Covariance of the normalised parameters, then of the coefficients in x and of the peak.
  Mat5 jtj;
  Vec5 jtr;
  normalEquations(c, s, &jtj, &jtr);
  const double s2 = rss / std::max(1, n - 5);
  const Mat5 cov = s2 * jtj.completeOrthogonalDecomposition().pseudoInverse();
  const Mat5 m = coefficientJacobian(c);
  const Mat5 coefficient_cov = m * cov * m.transpose();
  for (int k = 0; k < 5; ++k) fit.coefficient_std[k] = std::sqrt(std::max(0.0, coefficient_cov(k, k)));
  Vec5 grad;
  const Vec5 t0 = packed(c);
  for (int k = 0; k < 5; ++k) {
    const double h = 1e-6 * std::max(1.0, std::abs(t0(k)));
    FocusCurve plus = c, minus = c;
    Vec5 tp = t0, tm = t0;
    tp(k) += h;
    tm(k) -= h;
    unpack(tp, &plus);
    unpack(tm, &minus);
    grad(k) = (peakInside(plus, -2, 2) - peakInside(minus, -2, 2)) / (2 * h);
  }
  const double var_u = grad.transpose() * cov * grad;
  fit.peak_std = std::isfinite(var_u) ? c.scale * std::sqrt(std::max(0.0, var_u)) : 0;
  return fit;
}

}  // namespace semvs
