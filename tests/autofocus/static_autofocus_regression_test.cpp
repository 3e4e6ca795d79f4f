// The static methods on the simulated SEM (Table 1, scan speed 2) at 1000x, 5000x and 10000x: from initial
// defocus anywhere within +-10 DOF the fit and the servo law reach |error| <= DOF/4 in at most 12 frames; the
// sweep baseline's frame count and error are printed beside them (the README's table).
#include "sim_fixture.hpp"
#include "static_methods.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>
#include <string>

namespace semvs {
namespace {

using test::fit;
using test::golden;
using test::Method;
using test::servo;
using test::sweep;

struct Summary {
  int max_frames = 0;
  double max_abs_error_dof = 0;
  int failures = 0;  // runs with |error| > DOF/4
};

// Initial defocus values within +-10 DOF, off any regular grid of the methods' steps.
const double kStarts[] = {-10.0, -7.3, -4.1, -1.7, -0.35, 0.0, 0.6, 2.3, 5.2, 8.1, 10.0};

Summary runAll(const char* name, const Method& method, double magnification) {
  Summary sum;
  int k = 0;
  for (double d : kStarts) {
    Simulation sim = makeSimulation(
        test::autofocusScene(magnification, {}, 11 + k++ + static_cast<uint64_t>(magnification)));
    const double dof = sim.scene.sem.depthOfField();
    const double focus = sim.sem->sampleFocusDistance(sim.clock->now());
    EXPECT_TRUE(sim.sem->setWorkingDistance(focus + d * dof));
    const AutofocusResult r = method(*sim.sem, dof);
    EXPECT_TRUE(r.status.isOk()) << r.summary();
    const double e = (sim.sem->workingDistance() - sim.sem->sampleFocusDistance(sim.clock->now())) / dof;
    sum.max_frames = std::max(sum.max_frames, r.frames_used);
    sum.max_abs_error_dof = std::max(sum.max_abs_error_dof, std::abs(e));
    if (std::abs(e) > 0.25) ++sum.failures;
    std::printf("  %-6s %6.0fx start %+6.2f DOF: %2d frames, error %+6.3f DOF (%+8.3f um)  %s\n", name,
                magnification, d, r.frames_used, e, e * dof * 1e6, toString(r.stop));
  }
  return sum;
}

class StaticOnSim : public ::testing::TestWithParam<double> {};

TEST_P(StaticOnSim, FitAndServoReachQuarterDofWithinTwelveFrames) {
  const double mag = GetParam();
  const Summary f = runAll("fit", fit, mag);
  const Summary s = runAll("servo", servo, mag);
  const Summary g = runAll("golden", golden, mag);
  const Summary w = runAll("sweep", sweep, mag);
  std::printf(
      "| %6.0fx | fit %d frames, max |e| %.3f DOF | servo %d frames, max |e| %.3f DOF | golden %d frames, "
      "max |e| %.3f DOF (%d > DOF/4) | sweep %d frames, max |e| %.2f DOF (%d > DOF/4) |\n",
      mag, f.max_frames, f.max_abs_error_dof, s.max_frames, s.max_abs_error_dof, g.max_frames,
      g.max_abs_error_dof, g.failures, w.max_frames, w.max_abs_error_dof, w.failures);
  EXPECT_LE(f.max_frames, 12);
  EXPECT_EQ(f.failures, 0) << "fit: max |error| " << f.max_abs_error_dof << " DOF";
  EXPECT_LE(s.max_frames, 12);
  EXPECT_EQ(s.failures, 0) << "servo: max |error| " << s.max_abs_error_dof << " DOF";
  // The baseline takes its 22 frames whatever happens.
  EXPECT_EQ(w.max_frames, 22);
}

INSTANTIATE_TEST_SUITE_P(Magnifications, StaticOnSim, ::testing::Values(1000.0, 5000.0, 10000.0),
                         [](const ::testing::TestParamInfo<double>& i) {
                           return "x" + std::to_string(static_cast<int>(i.param));
                         });

}  // namespace
}  // namespace semvs

namespace semvs {
namespace {

// A noiseless frame far out of focus is smooth (grey-level std below 2) but it is a measurement: the one that
// says which way focus lies. No method may stop on it as if the beam were blanked.
TEST(StaticOnSimFarOutOfFocus, NoiselessFrameSixtyDofOutIsMeasuredNotLost) {
  const test::Method methods[] = {test::sweep, test::golden, test::fit, test::servo};
  const char* names[] = {"sweep", "golden", "fit", "servo"};
  for (int i = 0; i < 4; ++i) {
    Scene scene = loadScene(test::dataPath("scenes/default.yaml"));  // its tilted, shifted start pose
    scene.sem.noise_scale = 0;
    scene.sem.width = 128, scene.sem.height = 96;  // the cost of a frame 60 DOF out is its blur
    Simulation sim = makeSimulation(scene);
    const double dof = scene.sem.depthOfField();
    ASSERT_TRUE(sim.sem->setWorkingDistance(sim.sem->sampleFocusDistance(sim.clock->now()) + 2e-3));  // 60 DOF
    const AutofocusResult r = methods[i](*sim.sem, dof);
    EXPECT_NE(r.stop, AutofocusStop::kLostTexture) << names[i] << ": " << r.summary();
    EXPECT_EQ(r.lost_frames, 0) << names[i] << ": " << r.summary();
  }
}

}  // namespace
}  // namespace semvs
