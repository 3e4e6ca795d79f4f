// The depth feature on the texture bank's sparse texture at 1000x (bright particles on 6 % of a faint
// ground, data/textures/README.md), where 16 of the bank's 20 starts stopped as converged 1.1 to 3.4 um off
// in z (mean -1.7 um). Measured with the stage standing still (docs/servo.md, "The depth on a sparse
// sample"): the precise estimate is not biased, it follows the stage's z, and its pair std (4.5 um at
// level 2) is the predicted one; what was off was the goal f^* of the one desired view the 20 starts share
// (31 frames a side: std 0.8 .. 1.2 um; the 20 runs' mean error, -1.52 um, says that view's was about 1.5 um
// low) and a running mean whose weight stayed at depth_min_filter (0.04: std 0.9 um), both on a band of
// converge_depth (0.3 um).
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/features/sharpness.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"
#include "texture_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <vector>

namespace semvs {
namespace {

struct Stats {
  double mean = 0, sd = 0;
};
Stats stats(const std::vector<double>& v) {
  Stats s;
  for (double x : v) s.mean += x;
  s.mean /= static_cast<double>(v.size());
  for (double x : v) s.sd += (x - s.mean) * (x - s.mean);
  s.sd = std::sqrt(s.sd / (static_cast<double>(v.size()) - 1));
  return s;
}

// The predicted std of the goal f^* of a level (as setDesired computes it).
double goalStd(const DesiredView::LevelSharpness& ls) {
  return std::hypot(ls.G_plus_std, ls.G_minus_std) / std::abs(ls.response) / std::sqrt(2.0) *
         std::sqrt(1.0 / ls.frames_plus + 1.0 / ls.frames_minus);
}

struct DepthOnSparse : ::testing::Test {
  Scene scene;
  Simulation sim;
  HybridServoOptions options;

  void SetUp() override {
    scene = test::withBankTexture(loadScene(test::dataPath("scenes/default.yaml")), "sparse");
    scene.stage.initial_pose = scene.stage.desired_pose;
    sim = makeSimulation(scene);
    // These figures are the sparse texture's at the scene's scan speed 2 (the servo would take it slower:
    // HybridServoOptions::adapt_scan_speed).
    options.adapt_scan_speed = false;
  }

  StagePose moveTo(double dz) {
    StagePose p = scene.stage.desired_pose;
    p.z += dz;
    EXPECT_TRUE(sim.stage->move(p).isOk());
    StagePose q;
    EXPECT_TRUE(sim.stage->getPose(&q).isOk());
    return q;
  }

  // A desired view at the desired pose, the SEM at the scene's W (the pairs below leave it at W +- wobble).
  DesiredView acquire() {
    moveTo(0);
    EXPECT_TRUE(sim.sem->setWorkingDistance(scene.sem.working_distance).isOk());
    DesiredView d;
    EXPECT_TRUE(acquireDesired(*sim.sem, options, 8, sim.sampleInSem(sim.clock->now()), &d).isOk());
    return d;
  }

  cv::Mat frame(const DesiredView& d, int parity) {
    EXPECT_TRUE(sim.sem->setWorkingDistance(d.working_distance + parity * d.wobble).isOk());
    Frame f;
    EXPECT_TRUE(sim.sem->acquire(&f).isOk());
    return asMat(f.image).clone();
  }

  // The precise estimate of `level` with the measured response, as the servo builds it.
  DepthFeature precise(const DesiredView& d, int level) const {
    DepthFeatureOptions fo = options.depthFeature();
    fo.level = level;
    fo.far_switch = 1;  // pairError: always the precise estimate
    WobbleSample p = d.plus, m = d.minus;
    p.G = d.levels[level].G_plus, m.G = d.levels[level].G_minus;
    DepthFeature fine(d.image_plus, d.image_minus, p, m, d.wobble, beamModelFromSettings(scene.sem), fo);
    fine.setMeasuredResponse(d.levels[level].response);
    return fine;
  }

  // e = f^ - f^* of n sliding pairs at the current pose.
  std::vector<double> pairs(const DesiredView& d, DepthFeature& fine, int n) {
    std::vector<double> e;
    WobbleSample last;
    int parity = +1;
    for (int k = 0; k <= n; ++k) {
      const WobbleSample s = fine.measure(frame(d, parity));
      double f = 0;
      if (k > 0) e.push_back(parity > 0 ? fine.pairError(s, last, &f) : fine.pairError(last, s, &f));
      last = s;
      parity = -parity;
    }
    return e;
  }
};

// The precise estimate follows the stage's z with slope 1 and scatters as predicted: stage z +dz gives a
// mean e of dz + b, b the goal f^*'s error (common to all dz), within 3 standard errors (pairs sharing a
// frame: n / 2 independent) and 10 % of dz; the pair std within 30 % of the servo's prediction. Measured
// on main (31 goal frames a side): level 2, pair std 4.3 .. 5.3 um (4.54 predicted), b = +1.8 um; the mean
// e at 0, +-1, +-2, +-4 um: +1.83, +3.49 / +0.42, +1.63 / -1.33, +5.43 / -3.14 um.
TEST_F(DepthOnSparse, ThePreciseEstimateFollowsTheDepthWithThePredictedScatter) {
  const DesiredView d = acquire();
  HybridServo servo(*sim.sem, *sim.stage, sim.cMf, sim.sem->parallelCamera(),
                    beamModelFromSettings(scene.sem), options);
  servo.setDesired(d);
  const int level = servo.depthLevel();
  DepthFeature fine = precise(d, level);
  const double predicted = servo.depthErrorStd();
  std::printf("level %d: predicted pair std %.2f um, goal f^* %+.3f um (std %.3f um, %d / %d frames)\n",
              level, predicted * 1e6, fine.desiredFocusError() * 1e6, goalStd(d.levels[level]) * 1e6,
              d.levels[level].frames_plus, d.levels[level].frames_minus);
  const int n = 80;
  std::vector<double> offsets;
  for (double dz : {0.0, 4e-6, -4e-6}) {
    moveTo(dz);
    const Stats st = stats(pairs(d, fine, n));
    const double se = st.sd / std::sqrt(n / 2.0);
    std::printf("stage z %+.0f um: e mean %+.3f um, pair std %.3f um (standard error %.3f um)\n", dz * 1e6,
                st.mean * 1e6, st.sd * 1e6, se * 1e6);
    EXPECT_NEAR(st.sd / predicted, 1.0, 0.3) << "stage z " << dz * 1e6 << " um";
    offsets.push_back(st.mean - dz);
  }
  // The slope: the same offset b at every dz.
  const double se = predicted / std::sqrt(n / 2.0);
  EXPECT_NEAR(offsets[1], offsets[0], 3 * std::sqrt(2.0) * se + 0.4e-6);
  EXPECT_NEAR(offsets[2], offsets[0], 3 * std::sqrt(2.0) * se + 0.4e-6);
}

// The goal f^*: acquireDesired scans W +- wobble until its predicted std is within extra_goal_depth_std
// (or max_goal_frames a side), below max_goal_depth_std, where the servo may converge on it; over four
// views the f^* scatter is its prediction (within a factor of 2: four views). On main: 31 frames a side,
// goal std 0.80 .. 1.15 um predicted (this test failed there), 0.72 um measured over 8 views and 1.22 um over
// these 4. Now: 231 .. 256 frames a side, 0.30 .. 0.32 um predicted, 0.35 um measured over the 4.
TEST_F(DepthOnSparse, TheGoalIsScannedUntilItsStdAllowsConvergence) {
  std::vector<double> goal;
  double predicted = 0;
  for (int v = 0; v < 4; ++v) {
    const DesiredView d = acquire();
    HybridServo servo(*sim.sem, *sim.stage, sim.cMf, sim.sem->parallelCamera(),
                      beamModelFromSettings(scene.sem), options);
    servo.setDesired(d);
    const int level = servo.depthLevel();
    const DesiredView::LevelSharpness& ls = d.levels[level];
    const double sd = goalStd(ls);
    std::printf("view %d: level %d, f^* %+.3f um, predicted std %.3f um, %d / %d frames\n", v, level,
                precise(d, level).desiredFocusError() * 1e6, sd * 1e6, ls.frames_plus, ls.frames_minus);
    EXPECT_TRUE(sd <= options.extra_goal_depth_std ||
                std::min(ls.frames_plus, ls.frames_minus) >= options.max_goal_frames);
    EXPECT_LE(sd, options.max_goal_depth_std);
    goal.push_back(precise(d, level).desiredFocusError());
    predicted += sd / 4;
  }
  const Stats st = stats(goal);
  std::printf("f^* over 4 views: mean %+.3f um, sd %.3f um (predicted %.3f um)\n", st.mean * 1e6, st.sd * 1e6,
              predicted * 1e6);
  EXPECT_LT(st.sd, 2 * predicted);
}

}  // namespace
}  // namespace semvs
