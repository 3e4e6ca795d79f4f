// The rational focus curve G(x) = (p0 + p1 x + p2 x^2) / (q0 + q1 x + x^2): known coefficients back from
// exact and from noisy samples (scatter as the fit's covariance predicts), the refusals of degenerate data,
// and a real focus sweep of the simulated SEM (fit rms printed).
#include "semvs/tracking/focus_curve_fit.hpp"

#include "semvs/devices/sim/simulation.hpp"
#include "semvs/features/sharpness.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

namespace semvs {
namespace {

// A bell of half width w (x units) at x_c, height h over a floor g0, with a slight asymmetry p1:
// G = (g0 (x - xc)^2 + h w^2 + ...) / ((x - xc)^2 + w^2), written in the model's coefficients.
FocusCurve bell(double xc, double w, double h, double g0, double tilt) {
  const std::array<double, 2> q{xc * xc + w * w, -2 * xc};
  // numerator g0 D + h w^2 + tilt (x - xc) w^2 / w: expand in x.
  const double k = tilt * w;
  const std::array<double, 3> p{g0 * q[0] + h * w * w - k * xc, g0 * q[1] + k, g0};
  return FocusCurve::fromCoefficients(p, q);
}

struct Sweep {
  std::vector<double> x, g;
};

Sweep sample(const FocusCurve& c, double from, double to, int n, double noise = 0, uint64_t seed = 1) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0, 1);
  Sweep s;
  for (int i = 0; i < n; ++i) {
    const double x = from + (to - from) * i / (n - 1);
    s.x.push_back(x);
    s.g.push_back(c.evaluate(x) + noise * normal(rng));
  }
  return s;
}

// A sweep of working distances around 5 mm (the scale a real sweep has: metres, and micrometre features).
const FocusCurve kTruth = bell(5.0e-3 + 3e-6, 30e-6, 800, 120, 0.1);

TEST(FocusCurveFit, RecoversKnownCoefficientsPeakAndCurvatureFromExactSamples) {
  const Sweep s = sample(kTruth, 5.0e-3 - 150e-6, 5.0e-3 + 150e-6, 31);
  const FocusCurveFit fit = fitFocusCurve(s.x, s.g);
  std::printf("  exact: %s\n", fit.summary().c_str());
  const auto p = fit.curve.p(), pt = kTruth.p();
  const auto q = fit.curve.q(), qt = kTruth.q();
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(p[k], pt[k], 1e-6 * std::abs(pt[k])) << "p" << k;
  for (int k = 0; k < 2; ++k) EXPECT_NEAR(q[k], qt[k], 1e-9 * std::abs(qt[k])) << "q" << k;
  EXPECT_LT(fit.rms, 1e-9 * 920);
  // The peak of the truth, found on a fine grid, and its curvature by central differences.
  double best = 0, best_g = -1;
  for (int i = 0; i <= 200000; ++i) {
    const double x = 5.0e-3 - 50e-6 + 100e-6 * i / 200000;
    if (kTruth.evaluate(x) > best_g) best_g = kTruth.evaluate(x), best = x;
  }
  EXPECT_NEAR(fit.peak, best, 2e-9);
  EXPECT_NEAR(fit.peak_value, best_g, 1e-6 * best_g);
  const double h = 1e-7;  // a 300th of the bell's half width: truncation 1e-5 relative
  const double curvature =
      (kTruth.evaluate(best + h) - 2 * kTruth.evaluate(best) + kTruth.evaluate(best - h)) / (h * h);
  EXPECT_LT(fit.curvature, 0);
  EXPECT_NEAR(fit.curvature, curvature, 1e-4 * std::abs(curvature));
  // Evaluation and derivative agree with the truth's.
  for (double x : {4.9e-3, 5.0e-3, 5.05e-3}) {
    EXPECT_NEAR(fit.curve.evaluate(x), kTruth.evaluate(x), 1e-6);
    EXPECT_NEAR(fit.curve.derivative(x), kTruth.derivative(x), 1e-6 * std::abs(kTruth.derivative(5.05e-3)));
  }
}

// Noisy sweeps (noise 2 % of the peak height): over 200 draws the peak and the coefficients scatter as the
// covariance of the fit says (std within 25 %), their means are unbiased within 4 standard errors, and the
// fit's sigma estimates the noise.
TEST(FocusCurveFit, NoisySamplesScatterWithinTheCovariancePredictedStd) {
  const double noise = 16;
  const int draws = 200;
  double sum = 0, sum2 = 0, predicted = 0, sigma = 0;
  std::array<double, 5> csum{}, csum2{}, cpred{};
  const auto pt = kTruth.p();
  const auto qt = kTruth.q();
  const std::array<double, 5> truth{pt[0], pt[1], pt[2], qt[0], qt[1]};
  for (int d = 0; d < draws; ++d) {
    const Sweep s = sample(kTruth, 5.0e-3 - 150e-6, 5.0e-3 + 150e-6, 41, noise, 100 + d);
    const FocusCurveFit fit = fitFocusCurve(s.x, s.g);
    sum += fit.peak;
    sum2 += fit.peak * fit.peak;
    predicted += fit.peak_std;
    sigma += fit.sigma;
    const auto p = fit.curve.p();
    const auto q = fit.curve.q();
    const std::array<double, 5> c{p[0], p[1], p[2], q[0], q[1]};
    for (int k = 0; k < 5; ++k) {
      // Relative to the truth: q0 ~ 2.5e-5 carries its information in its 1e-9 digits.
      const double e = c[k] - truth[k];
      csum[k] += e;
      csum2[k] += e * e;
      cpred[k] += fit.coefficient_std[k];
    }
  }
  const double mean = sum / draws, std = std::sqrt(sum2 / draws - mean * mean);
  // The truth's peak (near 5.003 mm; the tilt moves it a little): the exact samples' fit.
  const Sweep exact = sample(kTruth, 5.0e-3 - 150e-6, 5.0e-3 + 150e-6, 41);
  const double peak = fitFocusCurve(exact.x, exact.g).peak;
  std::printf("  peak: mean error %+.3g m, std %.3g m, predicted %.3g m; sigma %.3g for %.3g\n", mean - peak,
              std, predicted / draws, sigma / draws, noise);
  EXPECT_NEAR(mean, peak, 4 * std / std::sqrt(draws));
  EXPECT_NEAR(std, predicted / draws, 0.25 * std);
  EXPECT_NEAR(sigma / draws, noise, 0.05 * noise);
  const char* names[5] = {"p0", "p1", "p2", "q0", "q1"};
  for (int k = 0; k < 5; ++k) {
    const double m = csum[k] / draws, sd = std::sqrt(csum2[k] / draws - m * m);
    std::printf("  %s: mean error %+.3g, std %.3g, predicted %.3g\n", names[k], m, sd, cpred[k] / draws);
    EXPECT_NEAR(m, 0, 4 * sd / std::sqrt(draws)) << names[k];
    EXPECT_NEAR(sd, cpred[k] / draws, 0.25 * sd) << names[k];
  }
}

TEST(FocusCurveFit, RefusesFewerThanSixSamples) {
  const Sweep s = sample(kTruth, 4.9e-3, 5.1e-3, 5);
  EXPECT_EQ(test::errorOf([&] { fitFocusCurve(s.x, s.g); }), "fitFocusCurve: 5 samples, expected at least 6");
}

TEST(FocusCurveFit, RefusesASweepThatDoesNotCrossFocus) {
  const Sweep s = sample(kTruth, 5.04e-3, 5.2e-3, 20);  // only the falling flank
  const std::string e = test::errorOf([&] { fitFocusCurve(s.x, s.g); });
  EXPECT_NE(e.find("no maximum of the fitted curve strictly inside"), std::string::npos) << e;
}

TEST(FocusCurveFit, RefusesMismatchedSizesNonFiniteValuesAndASinglePosition) {
  Sweep s = sample(kTruth, 4.9e-3, 5.1e-3, 10);
  std::vector<double> short_g(s.g.begin(), s.g.end() - 1);
  EXPECT_EQ(test::errorOf([&] { fitFocusCurve(s.x, short_g); }),
            "fitFocusCurve: 10 positions for 9 sharpness values, expected as many");
  Sweep bad = s;
  bad.g[3] = std::nan("");
  EXPECT_EQ(test::errorOf([&] { fitFocusCurve(bad.x, bad.g); }),
            "fitFocusCurve: sample 3 is not finite, expected finite x and G");
  std::vector<double> same(10, 5e-3);
  EXPECT_NE(test::errorOf([&] { fitFocusCurve(same, s.g); }).find("expected a sweep"), std::string::npos);
  FocusCurveFitOptions o;
  o.min_samples = 5;
  EXPECT_EQ(test::errorOf([&] { fitFocusCurve(s.x, s.g, o); }),
            "FocusCurveFitOptions.min_samples: expected at least 6 (five unknowns)");
}

// A valley (a curve that opens upwards) has no maximum: refused, not reported as a peak.
// A bell that barely rises above its floor (2 sigma of noise) is refused for its height.
TEST(FocusCurveFit, RefusesAPeakThatDoesNotRiseAboveTheNoise) {
  const FocusCurve faint = bell(5.0e-3, 30e-6, 2, 500, 0);
  Sweep s = sample(faint, 4.85e-3, 5.15e-3, 41);
  std::mt19937_64 rng(8);
  std::normal_distribution<double> normal(0, 1);
  for (double& g : s.g) g += normal(rng);
  const std::string e = test::errorOf([&] { fitFocusCurve(s.x, s.g); });
  std::printf("  faint: %s\n", e.c_str());
  EXPECT_NE(e.find("residual stds above the ends of the range, expected at least 5"), std::string::npos) << e;
}

TEST(FocusCurveFit, RefusesAnInvertedCurve) {
  Sweep s = sample(kTruth, 4.9e-3, 5.1e-3, 25);
  for (double& g : s.g) g = 1000 - g;
  const std::string e = test::errorOf([&] { fitFocusCurve(s.x, s.g); });
  std::printf("  inverted: %s\n", e.c_str());
  EXPECT_NE(e.find("no maximum of the fitted curve strictly inside"), std::string::npos) << e;
}

// Noise alone (no bell): the curve finds a spike between two samples (a near pole) there; refused for its
// width, not reported as a focus.
TEST(FocusCurveFit, RefusesPureNoise) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> normal(500, 5);
  std::vector<double> x, g;
  for (int i = 0; i < 30; ++i) {
    x.push_back(5e-3 + i * 1e-6);
    g.push_back(normal(rng));
  }
  const std::string e = test::errorOf([&] { fitFocusCurve(x, g); });
  std::printf("  noise: %s\n", e.c_str());
  EXPECT_NE(e.find("narrower than the samples' spacing"), std::string::npos) << e;
}

// A focus sweep of the simulated SEM (default scene at 1000x, scan speed 2, sample at rest in the focus
// plane): the gradient energy of each frame against the working distance, +-4 DOF in DOF/4 steps.
TEST(FocusCurveFit, FitsAFocusSweepOfTheSimulatedSem) {
  Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  Simulation sim = makeSimulation(scene);
  const double dof = scene.sem.depthOfField();
  const double w0 = scene.sem.working_distance;
  Sweep s;
  Frame frame;
  for (int i = -16; i <= 16; ++i) {
    const double w = w0 + i * dof / 4;
    ASSERT_TRUE(sim.sem->setWorkingDistance(w));
    ASSERT_TRUE(sim.sem->acquire(&frame));
    s.x.push_back(w);
    s.g.push_back(gradientEnergy(asMat(frame.image)));
  }
  const FocusCurveFit fit = fitFocusCurve(s.x, s.g);
  const double truth = sim.sem->sampleFocusDistance(sim.clock->now());
  std::printf("  sim sweep (DOF %.1f um): %s; peak - truth %+.3f um; G from %.1f to %.1f\n", dof * 1e6,
              fit.summary().c_str(), (fit.peak - truth) * 1e6, s.g.front(), fit.peak_value);
  EXPECT_NEAR(fit.peak, truth, dof / 20);
  EXPECT_LT(fit.rms, 0.02 * fit.peak_value);  // the model describes the sweep to 2 % of its peak
}

}  // namespace
}  // namespace semvs
