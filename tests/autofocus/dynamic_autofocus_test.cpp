// Algorithm 1 of Kudryavtsev et al. (Autofocus on moving object in SEM) step by step, the improved variant on
// a fake SEM (fake_sem.hpp), the run loop's faults, the normalized variance, the motion profiles and the
// error statistics.
#include "semvs/autofocus/dynamic_autofocus.hpp"
#include "semvs/autofocus/focus_error_stats.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/devices/sample_motion.hpp"
#include "semvs/features/sharpness.hpp"

#include "fake_sem.hpp"

#include <gtest/gtest.h>

#include <cstdio>

#include <cmath>
#include <random>

namespace semvs {
namespace {

constexpr double kDof = 33.333e-6;

TEST(DynamicAutofocus, AlgorithmOneSettingsAndAdamUpdate) {
  const DynamicAutofocusOptions o = paperOptions();
  EXPECT_EQ(o.alpha, 0.004);
  EXPECT_EQ(o.beta1, 0.6);
  EXPECT_EQ(o.beta2, 0.6);
  EXPECT_EQ(o.epsilon, 1e-8);
  EXPECT_EQ(o.dtheta, 1e-6);
  DynamicAutofocus af(o);
  const double theta0 = 5e-3, dt = 1e-6;
  // Line 11: the first frame at theta + d dtheta with d = 1.
  EXPECT_DOUBLE_EQ(af.start(theta0, kDof, 1e-3, 50e-3, 0.0), theta0 + dt);
  // Lines 16-17: then theta - d dtheta.
  EXPECT_DOUBLE_EQ(af.update(20.0, 0.22, 0.33), theta0 - dt);
  // Lines 20-24 with f(+) = 20, f(-) = 20.5: f' = -0.25 per um = -250 per mm, g = 250,
  // m = 0.4 g, v = 0.4 g^2, theta -= alpha m / sqrt(v + eps) (mm).
  const double next = af.update(20.5, 0.44, 0.55);
  const double g = 250.0, m = 0.4 * g, v = 0.4 * g * g;
  const double theta1 = theta0 - 0.004 * m / std::sqrt(v + 1e-8) * 1e-3;
  EXPECT_NEAR(af.theta(), theta1, 1e-15);
  EXPECT_LT(af.theta(), theta0);                    // sharper at the lower setting: theta moves down
  EXPECT_NEAR(std::abs(next - theta1), dt, 1e-15);  // line 26: theta + d dtheta with the new d
  EXPECT_EQ(af.updates(), 1);
}

TEST(DynamicAutofocus, RandomDirectionTakesBothSigns) {
  DynamicAutofocus af(paperOptions());
  af.start(5e-3, kDof, 1e-3, 50e-3, 0.0);
  int plus = 0, minus = 0;
  double t = 0;
  for (int k = 0; k < 200; ++k) {
    t += 0.22;
    af.update(10.0, t, t + 0.11);  // first of a pair
    t += 0.22;
    const double wd = af.update(10.0, t, t + 0.11);  // equal sharpness: theta stays
    (wd > af.theta() ? plus : minus)++;
  }
  EXPECT_NEAR(af.theta(), 5e-3, 1e-15);
  EXPECT_GT(plus, 70);
  EXPECT_GT(minus, 70);
}

TEST(DynamicAutofocus, StaysInsideTheLimits) {
  DynamicAutofocus af(paperOptions());
  const double lo = 4.99e-3, hi = 5.01e-3;
  double wd = af.start(hi, kDof, lo, hi, 0.0);
  double t = 0;
  for (int k = 0; k < 400; ++k) {
    // A sharpness that always rises with the working distance pushes theta up against the limit.
    t += 0.22;
    wd = af.update(wd * 1e3, t, t + 0.11);
    EXPECT_LE(wd, hi);
    EXPECT_GE(wd, lo);
  }
  EXPECT_LE(af.theta(), hi);
}

TEST(DynamicAutofocus, ImprovedConvergesOnAStaticSampleAndCalibratesItsWidth) {
  test::FakeSem::Options o;
  test::FakeSem sem(o);
  const double dof = o.dof();
  DynamicAutofocusOptions options = improvedOptions();
  options.scale.depth_of_field = dof;
  DynamicRunOptions run;
  run.frames = 60;
  run.initial_theta = o.working_distance + 0.3 * dof;
  double sum_abs = 0;
  int n = 0;
  const DynamicResult r = runDynamicAutofocus(sem, options, run, [&](const Frame&, const FocusSample& s) {
    if (s.frame >= 30) sum_abs += std::abs(s.estimate - o.working_distance), ++n;
  });
  ASSERT_EQ(r.summary.stop, AutofocusStop::kFinished);
  EXPECT_EQ(r.summary.frames_used, 60);
  EXPECT_EQ(r.theta.size(), 60u);
  EXPECT_LT(sum_abs / n, dof / 8);
  // The run ends at the estimate, not on one side of the dither.
  EXPECT_DOUBLE_EQ(sem.workingDistance(), r.summary.working_distance);
  EXPECT_NEAR(r.summary.working_distance, r.theta.back(), 1e-15);
}

// The adaptive dither: on a still sample the filter's std falls and the dither with it, below the fixed
// DOF/8 of the alpha-beta variant but not below DOF/32; when the sample starts to move the innovations
// widen the filter and the dither grows again. On the normalized variance: the fake's blur stays below a
// pixel inside the DOF, so that both measures respond to 8 um of defocus by less than one frame's noise
// (ln S change / noise 0.6 for S, 0.8 for the Tenengrad), the start's width fit falls back on its prior
// and, with that width, the Tenengrad's larger ln noise (0.004 against 0.0027) keeps the dither near
// 3.5 um on seed 7 although its estimate is closer (3.4 against 4.4 um rms): a test of the dither's
// adaptation, not of the measure (the simulator's regression compares those). The start is not widened
// (calibration_widen_dof empty): measured at 1 or 3 DOF, the fake's flat curve gives a width whose honest
// measurement noise keeps the dither at its top, and the adaptation would not show.
TEST(DynamicAutofocus, ImprovedDitherShrinksOnAStillSampleAndGrowsWhenItMoves) {
  test::FakeSem::Options o;
  const double w0 = o.working_distance, dof = o.dof(), t_move = 30, speed = 30e-6;
  test::FakeSem sem(o, [=](double t) { return t < t_move ? w0 : w0 - speed * (t - t_move); });
  DynamicAutofocusOptions options = improvedOptions();
  options.measure = SharpnessMeasure::kNormalizedVariance;
  options.calibration_widen_dof.clear();
  options.scale.depth_of_field = dof;
  DynamicAutofocus af(options);
  const MicroscopeLimits& lim = sem.limits();
  double wd = af.start(w0, dof, lim.working_distance_min, lim.working_distance_max, 0.0);
  double still = 0, moving = 0, lo = 1, hi = 0;
  int n_still = 0, n_moving = 0;
  Frame frame;
  for (int i = 0; i < 170; ++i) {  // 37 s: 30 s still, then 7 s at 30 um/s
    ASSERT_TRUE(sem.setWorkingDistance(wd).isOk());
    ASSERT_TRUE(sem.acquire(&frame).isOk());
    wd = af.update(dynamicSharpness(options, asMat(frame.image)), frame.timestamp,
                   frame.timestamp + 0.5 * sem.frameTime());
    if (i >= 60 && frame.timestamp < t_move) still += af.dtheta(), ++n_still;
    if (frame.timestamp > t_move + 1.5) moving += af.dtheta(), ++n_moving;
    lo = std::min(lo, af.dtheta()), hi = std::max(hi, af.dtheta());
  }
  ASSERT_GT(n_still, 0);
  ASSERT_GT(n_moving, 0);
  EXPECT_LT(still / n_still, 0.75 * dof / 8);
  EXPECT_GT(moving / n_moving, 1.3 * still / n_still);
  EXPECT_GE(lo, dof / 32 - 1e-12);
  EXPECT_LE(hi, dof / 8 + 1e-12);
  std::printf("  dither: still %.2f um, moving %.2f um, range %.2f..%.2f um\n", 1e6 * still / n_still,
              1e6 * moving / n_moving, 1e6 * lo, 1e6 * hi);
}

TEST(DynamicAutofocus, ImprovedFollowsAConstantSpeedWithoutLag) {
  test::FakeSem::Options o;
  const double w0 = o.working_distance, dof = o.dof(), speed = 15e-6;
  test::FakeSem sem(o, [=](double t) { return w0 - speed * t; });
  DynamicAutofocusOptions options = improvedOptions();
  options.scale.depth_of_field = dof;
  DynamicRunOptions run;
  run.frames = 120;
  double sum = 0;
  int n = 0;
  const DynamicResult r = runDynamicAutofocus(sem, options, run, [&](const Frame& f, const FocusSample& s) {
    if (s.frame >= 60) sum += s.estimate - sem.focusAt(f.timestamp), ++n;
  });
  // Velocity prediction: the mean error at constant speed is a small fraction of the DOF, and the predicted
  // velocity is the focus velocity.
  EXPECT_LT(std::abs(sum / n), dof / 10);
  EXPECT_NEAR(r.velocity.back(), -speed, 0.3 * speed);
}

TEST(DynamicAutofocus, FaultsEndTheRunWithTheLastGoodWorkingDistance) {
  for (int fault = 0; fault < 2; ++fault) {
    test::FakeSem::Options o;
    test::FakeSem sem(o);
    DynamicAutofocusOptions options = paperOptions();
    options.scale.depth_of_field = o.dof();
    DynamicRunOptions run;
    run.frames = 50;
    double last_wd = 0;
    int seen = 0;
    const DynamicResult r = runDynamicAutofocus(sem, options, run, [&](const Frame& f, const FocusSample&) {
      last_wd = f.working_distance;
      if (++seen == 7)
        (fault == 0 ? sem.timeouts_after : sem.refuse_after) = fault == 0 ? sem.frames : sem.sets;
    });
    EXPECT_EQ(r.summary.frames_used, 7);
    EXPECT_EQ(r.summary.stop, fault == 0 ? AutofocusStop::kFrameTimeout : AutofocusStop::kSetFailed);
    EXPECT_TRUE(r.summary.restored);
    EXPECT_FALSE(r.summary.converged);
    if (fault == 1) {
      EXPECT_DOUBLE_EQ(sem.workingDistance(), last_wd);
    } else {
      EXPECT_DOUBLE_EQ(sem.workingDistance(), r.summary.trace.back().working_distance);
    }
  }
}

TEST(DynamicAutofocus, OptionsValidateNamesTheField) {
  DynamicAutofocusOptions o;
  o.beta1 = 1.0;
  EXPECT_THROW(o.validate(), Error);
  o = DynamicAutofocusOptions{};
  o.dtheta = 0;
  o.dtheta_dof = 0.5;  // dtheta must be at least 4x below the DOF
  try {
    o.validate();
    FAIL() << "accepted dtheta_dof = 0.5";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("dtheta_dof"), std::string::npos);
  }
  o = improvedOptions();
  o.filter = DynamicAutofocusOptions::Filter::kAlphaBeta;  // the adaptive dither needs the Kalman's std
  try {
    o.validate();
    FAIL() << "accepted dither_gain > 0 with the alpha-beta filter";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("dither_gain"), std::string::npos);
  }
  o = improvedOptions();
  o.process_noise = 2 * o.process_noise_max;
  EXPECT_THROW(o.validate(), Error);
  test::FakeSem sem(test::FakeSem::Options{});
  DynamicRunOptions run;
  run.frames = 1;
  EXPECT_THROW(runDynamicAutofocus(sem, DynamicAutofocusOptions{}, run), Error);
}

// The paper's mode keeps the paper's normalized variance; the improved one measures the Tenengrad (the
// better ratio of defocus response to frame noise on the simulated SEM, docs/autofocus.md), over the roi.
TEST(DynamicAutofocus, MeasurePerVariant) {
  std::mt19937 rng(7);
  vpImage<unsigned char> img(64, 80);
  for (unsigned i = 0; i < img.getSize(); ++i) img.bitmap[i] = static_cast<unsigned char>(rng() % 256);
  const cv::Mat m = asMat(img);
  EXPECT_EQ(paperOptions().measure, SharpnessMeasure::kNormalizedVariance);
  EXPECT_EQ(alphaBetaOptions().measure, SharpnessMeasure::kNormalizedVariance);
  EXPECT_EQ(improvedOptions().measure, SharpnessMeasure::kNormalizedTenengrad);
  EXPECT_EQ(dynamicSharpness(paperOptions(), m), normalizedVariance(m));
  DynamicAutofocusOptions o = improvedOptions();
  EXPECT_EQ(dynamicSharpness(o, m), normalizedTenengrad(m));
  o.roi = cv::Rect(5, 6, 30, 20);
  EXPECT_EQ(dynamicSharpness(o, m), normalizedTenengrad(m, o.roi));
  EXPECT_NE(dynamicSharpness(o, m), normalizedTenengrad(m));
}

TEST(NormalizedVariance, EightBitPathEqualsTheFloatDefinition) {
  std::mt19937 rng(3);
  vpImage<unsigned char> img(97, 131);
  for (unsigned i = 0; i < img.getSize(); ++i) img.bitmap[i] = static_cast<unsigned char>(rng() % 256);
  cv::Mat m;
  asMat(img).convertTo(m, CV_32F);  // the float path: cv::meanStdDev
  EXPECT_NEAR(normalizedVariance(img), normalizedVariance(m), 1e-6 * normalizedVariance(m));
  const cv::Rect roi(10, 5, 40, 30);
  EXPECT_NEAR(normalizedVariance(img, roi), normalizedVariance(m, roi), 1e-6 * normalizedVariance(m, roi));
  // By hand on a 2x2 image: mean 2, population variance 1, S = 0.5.
  vpImage<unsigned char> small(2, 2);
  small[0][0] = 1, small[0][1] = 3, small[1][0] = 1, small[1][1] = 3;
  EXPECT_DOUBLE_EQ(normalizedVariance(small), 0.5);
  vpImage<unsigned char> flat(8, 8, 77), black(8, 8, 0);
  EXPECT_EQ(normalizedVariance(flat), 0.0);
  EXPECT_EQ(normalizedVariance(black), 0.0);
  EXPECT_THROW(normalizedVariance(img, cv::Rect(500, 500, 10, 10)), Error);
}

TEST(SampleMotion, ParsesTheToolSyntax) {
  const SampleMotion s = parseSampleMotion("sine:axis=z,max_speed=10e-6,period=20");
  ASSERT_EQ(s.terms.size(), 1u);
  EXPECT_EQ(s.terms[0].kind, MotionTerm::Kind::kSine);
  EXPECT_EQ(s.terms[0].axis, 2);
  EXPECT_NEAR(s.twistAt(5.0)[2], 10e-6, 1e-18);  // a quarter period: the peak
  EXPECT_NEAR(s.twistAt(10.0)[2], 0.0, 1e-15);
  const SampleMotion r = parseSampleMotion("rotate:axis=x,speed_deg=0.2,pivot=0;2e-3;0");
  ASSERT_EQ(r.terms.size(), 1u);
  EXPECT_EQ(r.terms[0].kind, MotionTerm::Kind::kRotate);
  EXPECT_NEAR(r.twistAt(3.0)[3], deg2rad(0.2), 1e-15);
  ASSERT_NE(r.pivotTerm(), nullptr);
  EXPECT_EQ(r.pivotTerm()->pivot.y(), 2e-3);
  EXPECT_FALSE(parseSampleMotion("none").moving());
  for (const char* bad : {"wobble:axis=z", "sine:axis=w,max_speed=1", "sine:axis=z", "sine:max_speed=abc",
                          "rotate:axis=x,speed_deg=0.2,pivot=1;2", "sine:axis=z,max_speed=1,period=0",
                          "rotate:speed_deg=1,colour=red"})
    EXPECT_THROW(parseSampleMotion(bad), Error) << bad;
}

TEST(FocusErrorStats, MeanStdMaxAndInDof) {
  FocusErrorStats s(10e-6);
  for (double e : {-6e-6, -2e-6, 2e-6, 6e-6}) s.add(e);
  EXPECT_NEAR(s.mean(), 0.0, 1e-18);
  EXPECT_NEAR(s.stddev(), std::sqrt((36 + 4 + 4 + 36) / 4.0) * 1e-6, 1e-15);
  EXPECT_DOUBLE_EQ(s.maxAbs(), 6e-6);
  EXPECT_DOUBLE_EQ(s.inDofFraction(), 0.5);  // |e| <= 5 um
}

}  // namespace
}  // namespace semvs
