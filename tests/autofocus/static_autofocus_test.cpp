// The static methods on a small fake SEM (fake_sem.hpp, independent of the project's simulator): the model
// vertex, the sweep's frames, golden/fit/servo from defocus within +-10 DOF, the limits, faults, options.
#include "fake_sem.hpp"
#include "static_methods.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <string>

namespace semvs {
namespace {

using test::fit;
using test::golden;
using test::Method;
using test::servo;

// Runs `method` from `defocus_dof` DOF off focus; returns the final error in DOF.
double errorAfter(const Method& method, double defocus_dof, AutofocusResult* result, uint64_t seed = 7) {
  test::FakeSem::Options o;
  o.seed = seed;
  test::FakeSem sem(o);
  const double dof = o.dof();
  EXPECT_TRUE(sem.setWorkingDistance(o.working_distance + defocus_dof * dof));
  *result = method(sem, dof);
  return (sem.workingDistance() - sem.focusAt(sem.clock->now())) / dof;
}

TEST(LogQuadraticVertex, ExactOnAGaussianAndRefusesMinima) {
  const double peak = 5.0012e-3, w = 20e-6;
  std::vector<double> x, y;
  for (double d : {-30e-6, -10e-6, 4e-6, 25e-6}) {
    x.push_back(5e-3 + d);
    y.push_back(3.0 * std::exp(-(x.back() - peak) * (x.back() - peak) / (2 * w * w)));
  }
  double v = 0;
  ASSERT_TRUE(logQuadraticVertex(x, y, &v));
  EXPECT_NEAR(v, peak, 1e-12);
  // A valley (log-curve opening upwards), a non-positive value and too few points are refused.
  EXPECT_FALSE(logQuadraticVertex({1, 2, 3}, {2, 1, 2}, &v));
  EXPECT_FALSE(logQuadraticVertex({1, 2, 3}, {1, 0, 1}, &v));
  EXPECT_FALSE(logQuadraticVertex({1, 2}, {1, 2}, &v));
  EXPECT_FALSE(logQuadraticVertex({2, 2, 2}, {1, 2, 1}, &v));
}

TEST(SweepAutofocus, TwoPassesTake22FramesAtTheirSteps) {
  test::FakeSem::Options o;
  test::FakeSem sem(o);
  ASSERT_TRUE(sem.setWorkingDistance(o.working_distance + 7e-6));
  const AutofocusResult r = sweepAutofocus(sem);
  ASSERT_EQ(r.frames_used, 22);
  ASSERT_EQ(r.trace.size(), 22u);
  const double w0 = o.working_distance + 7e-6;
  for (int i = 0; i < 11; ++i) EXPECT_NEAR(r.trace[i].working_distance, w0 - 25e-6 + 5e-6 * i, 1e-12);
  // The fine pass is centred on the coarse pass's sharpest frame, 1 um apart.
  double best = r.trace[0].working_distance, best_s = r.trace[0].sharpness;
  for (int i = 1; i < 11; ++i)
    if (r.trace[i].sharpness > best_s) best_s = r.trace[i].sharpness, best = r.trace[i].working_distance;
  for (int i = 0; i < 11; ++i) EXPECT_NEAR(r.trace[11 + i].working_distance, best - 5e-6 + 1e-6 * i, 1e-12);
  EXPECT_TRUE(r.converged);
  // Its pick is the sharpest of noisy samples on a flat top: in focus, not better.
  EXPECT_LE(std::abs(sem.workingDistance() - o.working_distance), 0.5 * o.dof());
}

TEST(SweepAutofocus, FocusOutsideTheFirstSpanIsNotConverged) {
  test::FakeSem::Options o;
  test::FakeSem sem(o);
  ASSERT_TRUE(sem.setWorkingDistance(o.working_distance + 5 * o.dof()));  // 167 um: far outside +-25 um
  const AutofocusResult r = sweepAutofocus(sem);
  EXPECT_EQ(r.frames_used, 22);
  EXPECT_FALSE(r.converged);
  EXPECT_GT(std::abs(sem.workingDistance() - o.working_distance), o.dof());
}

struct MethodCase {
  const char* name;
  Method method;
  int max_frames;
};

class StaticMethods : public ::testing::TestWithParam<int> {};

TEST_P(StaticMethods, ReachQuarterDofFromWithinTenDof) {
  // Golden section: 2 + ln(24 / 0.5) / ln(1.618) = 11 frames for its 0.5 DOF bracket.
  const MethodCase cases[] = {{"fit", fit, 12}, {"servo", servo, 12}, {"golden", golden, 11}};
  const MethodCase& c = cases[GetParam()];
  int k = 0;
  for (double d : {-10.0, -6.3, -2.2, -0.4, 0.0, 0.7, 3.1, 6.9, 9.8}) {
    AutofocusResult r;
    const double e = errorAfter(c.method, d, &r, 100 + k++);
    EXPECT_LE(std::abs(e), 0.25) << c.name << " from " << d << " DOF: " << r.summary();
    EXPECT_LE(r.frames_used, c.max_frames) << c.name << " from " << d << " DOF";
    EXPECT_TRUE(r.status.isOk());
  }
}

INSTANTIATE_TEST_SUITE_P(FitServoGolden, StaticMethods, ::testing::Values(0, 1, 2));

TEST(StaticMethods, StayInsideTheWorkingDistanceLimits) {
  const MethodCase cases[] = {{"fit", fit, 12}, {"servo", servo, 12}, {"golden", golden, 12}};
  for (const MethodCase& c : cases) {
    const Method& m = c.method;
    test::FakeSem::Options o;
    test::FakeSem sem(o);
    const double dof = o.dof();
    // The lower limit 1 DOF below focus: every method's first probes would go further.
    sem.limits_.working_distance_min = o.working_distance - dof;
    ASSERT_TRUE(sem.setWorkingDistance(o.working_distance - 0.5 * dof));
    const AutofocusResult r = m(sem, dof);
    for (const FocusSample& s : r.trace) EXPECT_GE(s.working_distance, sem.limits_.working_distance_min);
    // Golden section is not held to DOF/4 (noise on the flat top can mislead its last reductions): in focus.
    const double tol = std::string(c.name) == "golden" ? 0.5 : 0.25;
    EXPECT_LE(std::abs(sem.workingDistance() - o.working_distance), tol * dof)
        << c.name << ": " << r.summary();
  }
}

TEST(StaticMethods, FrameTimeoutRestoresTheLastGoodWorkingDistance) {
  for (const Method& m : {Method(fit), Method(servo), Method(golden)}) {
    test::FakeSem::Options o;
    test::FakeSem sem(o);
    ASSERT_TRUE(sem.setWorkingDistance(o.working_distance + 2 * o.dof()));
    sem.timeouts_after = 3;
    const AutofocusResult r = m(sem, o.dof());
    ASSERT_EQ(r.frames_used, 3);
    EXPECT_EQ(r.stop, AutofocusStop::kFrameTimeout);
    EXPECT_EQ(r.status.code(), StatusCode::kTimeout);
    EXPECT_TRUE(r.restored);
    // The failed scan was at a new setting; the microscope is back at the third frame's.
    EXPECT_DOUBLE_EQ(sem.workingDistance(), r.trace.back().working_distance);
  }
}

TEST(StaticMethods, RefusedSettingEndsTheRun) {
  test::FakeSem::Options o;
  test::FakeSem sem(o);
  ASSERT_TRUE(sem.setWorkingDistance(o.working_distance + 2 * o.dof()));
  sem.sets = 0;
  sem.refuse_after = 2;
  const AutofocusResult r = fit(sem, o.dof());
  EXPECT_EQ(r.stop, AutofocusStop::kSetFailed);
  EXPECT_EQ(r.status.code(), StatusCode::kCommunicationFailed);
  EXPECT_EQ(r.frames_used, 3);  // the first frame needs no set
  EXPECT_DOUBLE_EQ(sem.workingDistance(), r.trace.back().working_distance);
  EXPECT_FALSE(r.converged);
}

TEST(StaticMethods, FrameBudgetIsRespected) {
  test::FakeSem::Options o;
  test::FakeSem sem(o);
  ASSERT_TRUE(sem.setWorkingDistance(o.working_distance + 8 * o.dof()));
  GoldenOptions g;
  g.scale.depth_of_field = o.dof();
  g.probe.max_frames = 5;
  const AutofocusResult r = goldenAutofocus(sem, g);
  EXPECT_EQ(r.frames_used, 5);
  EXPECT_EQ(r.stop, AutofocusStop::kFrameBudget);
  EXPECT_FALSE(r.converged);
}

TEST(StaticOptions, ValidateNamesTheField) {
  auto message = [](const std::function<void()>& f) {
    try {
      f();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  SweepOptions s;
  s.passes = {{1e-6, 2e-6}};
  EXPECT_NE(message([&] { s.validate(); }).find("span"), std::string::npos);
  FitOptions f;
  f.bracket_growth = 0.5;
  EXPECT_NE(message([&] { f.validate(); }).find("bracket_growth"), std::string::npos);
  ServoOptions v;
  v.trust_shrink = 1.5;
  EXPECT_NE(message([&] { v.validate(); }).find("trust_shrink"), std::string::npos);
  GoldenOptions g;
  g.probe.max_frames = 0;
  EXPECT_NE(message([&] { g.validate(); }).find("max_frames"), std::string::npos);
  FocusScale sc;
  sc.aperture = 0;
  EXPECT_NE(message([&] { sc.validate(); }).find("aperture"), std::string::npos);
}

TEST(FocusScale, EstimatesTheDofFromTheMicroscope) {
  test::FakeSem::Options o;
  test::FakeSem sem(o);
  FocusScale s;  // aperture 30 um
  // 2 p WD / A with p = 1 / (8970 * 1000) m.
  EXPECT_NEAR(s.resolve(sem), 2 * (1.0 / 8.97e6) * 5e-3 / 30e-6, 1e-12);
  s.depth_of_field = 12e-6;
  EXPECT_EQ(s.resolve(sem), 12e-6);
}

}  // namespace
}  // namespace semvs
