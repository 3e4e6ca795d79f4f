// The depth feature at 500x (depth of field 67 um; gold at 120 nm per texture pixel, so that the sample fills
// the 228 x 171 um field), where 6 of 20 chain starts used to stop as converged 1.3 to 3.7 um off in z, all
// on one side, with a predicted z std of 0.28 to 0.54 um (docs/servo.md, "The sign ambiguity of sharpness").
// The precise estimate is not biased there; the far estimate scatters by about far_switch at the goal (its
// spikes were confirmed about once in ten pairs); and the running mean held the pairs of the approach.
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/features/sharpness.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <memory>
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

struct DepthAt500x : ::testing::Test {
  Scene scene;
  Simulation sim;
  HybridServoOptions options;
  DesiredView desired;
  std::unique_ptr<HybridServo> servo;
  int finest = 0;

  void SetUp() override {
    scene = loadScene(test::dataPath("scenes/default.yaml"));
    scene.sem.magnification = 500;
    scene.sample.texture_pixel_size = 120e-9;
    scene.stage.initial_pose = scene.stage.desired_pose;
    sim = makeSimulation(scene);
    ASSERT_TRUE(acquireDesired(*sim.sem, options, 8, sim.sampleInSem(sim.clock->now()), &desired).isOk());
    servo = std::make_unique<HybridServo>(*sim.sem, *sim.stage, sim.cMf, sim.sem->parallelCamera(),
                                          beamModelFromSettings(scene.sem), options);
    servo->setDesired(desired);
    finest = static_cast<int>(options.pyramid.size()) - 1;
  }

  // The stage at the desired pose + dz (metres, stage z), read back.
  StagePose moveTo(double dz) {
    StagePose p = scene.stage.desired_pose;
    p.z += dz;
    EXPECT_TRUE(sim.stage->move(p).isOk());
    StagePose q;
    EXPECT_TRUE(sim.stage->getPose(&q).isOk());
    return q;
  }

  // One frame at W + parity wobble.
  cv::Mat frame(int parity) {
    EXPECT_TRUE(sim.sem->setWorkingDistance(desired.working_distance + parity * desired.wobble).isOk());
    Frame f;
    EXPECT_TRUE(sim.sem->acquire(&f).isOk());
    return asMat(f.image).clone();
  }

  // The servo's fineStep on `frames` frames at alternating sides, the stage standing still at `pose`.
  std::vector<ServoIteration> iterate(int frames, const StagePose& pose, int* parity) {
    std::vector<ServoIteration> out;
    for (int k = 0; k < frames; ++k) {
      ServoIteration it;
      servo->fineStep(frame(*parity), *parity, finest, pose, &it);
      out.push_back(it);
      *parity = -*parity;
    }
    return out;
  }
};

// The precise estimate against the truth: stage z +dz gives e = f^ - f^* of +dz (f = W - cZ), at the goal 0.
// Its mean over 40 pairs is within 3 of its standard errors (pairs sharing a frame: n / 2 independent) and
// 10 % of dz of the truth: f^* is not biased at 500x.
TEST_F(DepthAt500x, ThePreciseEstimateIsUnbiasedAboutTheGoal) {
  const int level = servo->depthLevel();
  DepthFeatureOptions fo = options.depthFeature();
  fo.level = level;
  fo.far_switch = 1;  // pairError: always the precise estimate
  WobbleSample p = desired.plus, m = desired.minus;
  p.G = desired.levels[level].G_plus, m.G = desired.levels[level].G_minus;
  DepthFeature fine(desired.image_plus, desired.image_minus, p, m, desired.wobble,
                    beamModelFromSettings(scene.sem), fo);
  fine.setMeasuredResponse(desired.levels[level].response);
  for (double dz : {0.0, 1e-6, -1e-6, 2e-6, -2e-6, 4e-6, -4e-6}) {
    moveTo(dz);
    std::vector<double> e;
    WobbleSample last;
    int parity = +1;
    for (int k = 0; k < 41; ++k) {
      const WobbleSample s = fine.measure(frame(parity));
      double f = 0;
      if (k > 0) e.push_back(parity > 0 ? fine.pairError(s, last, &f) : fine.pairError(last, s, &f));
      last = s;
      parity = -parity;
    }
    const Stats st = stats(e);
    const double se = st.sd / std::sqrt(e.size() / 2.0);
    std::printf("level %d, stage z %+.0f um: e mean %+.3f um, pair std %.3f um (standard error %.3f um)\n",
                level, dz * 1e6, st.mean * 1e6, st.sd * 1e6, se * 1e6);
    EXPECT_NEAR(st.mean, dz, 3 * se + 0.1 * std::abs(dz)) << "stage z " << dz * 1e6 << " um";
  }
}

// At the goal one far pair scatters by about far_switch (16 um) at 500x: before, two successive pairs beyond
// it on the same side came about once in ten pairs and each such confirmed spike of ~20 um moved the stage by
// up to 3 um and put 0.8 um into the running mean. The far estimate's pair std predicted from the desired
// frames is its measured scatter within 30 %; the switch is 4 of it; and no pair of 81 at the goal takes
// the far estimate.
TEST_F(DepthAt500x, TheFarEstimateDoesNotTakeOverAtTheGoal) {
  DepthFeatureOptions fo = options.depthFeature();
  fo.level = servo->depthLevel();
  fo.far_switch = 1e-12, fo.far_switch_k = 0;  // pairError: always the far estimate
  DepthFeature far(desired.image_plus, desired.image_minus, desired.plus, desired.minus, desired.wobble,
                   beamModelFromSettings(scene.sem), fo);
  const double predicted = far.predictedFarPairStd(desired.G_far_std, desired.G_far_std);
  const StagePose pose = moveTo(0);
  std::vector<double> e_far;
  WobbleSample last;
  int parity = +1;
  std::vector<ServoIteration> its;
  for (int k = 0; k < 82; ++k) {
    const cv::Mat image = frame(parity);
    const WobbleSample s = far.measure(image);
    double f = 0;
    if (k > 0) e_far.push_back(parity > 0 ? far.pairError(s, last, &f) : far.pairError(last, s, &f));
    last = s;
    ServoIteration it;
    servo->fineStep(image, parity, finest, pose, &it);
    if (k > 0) its.push_back(it);
    parity = -parity;
  }
  const Stats st = stats(e_far);
  std::printf("far estimate at the goal: mean %+.2f um, pair std %.2f um measured, %.2f um predicted\n",
              st.mean * 1e6, st.sd * 1e6, predicted * 1e6);
  EXPECT_NEAR(predicted / st.sd, 1.0, 0.3);
  double largest = 0;
  for (const ServoIteration& it : its) largest = std::max(largest, std::abs(it.step(2)));
  std::printf("largest |e| the loop used: %.2f um\n", largest * 1e6);
  // The precise estimate's pair std is about 1 um here: 6 of it is no far takeover (those read 16 um and
  // more).
  EXPECT_LT(largest, 6 * servo->depthErrorStd());
}

// The running mean follows the stage: after 40 pairs at stage z + 3 um it reads about 3 um; the stage then
// moves to the goal, and 2 pairs later the mean reads the goal within 3 of its predicted std. Before, it took
// depth_min_filter (0.04) per new pair and kept the pairs measured elsewhere (2.9 um there); in a run it held
// the pairs of the approach, and 2 of the 500x chain's 20 starts stopped 1.00 and 1.08 um off.
TEST_F(DepthAt500x, TheRunningMeanFollowsTheStagesMotion) {
  int parity = +1;
  const std::vector<ServoIteration> off = iterate(41, moveTo(3e-6), &parity);
  const double before = off.back().filtered_depth_error;
  std::printf("running mean at stage z + 3 um: %+.3f um (std %.3f um)\n", before * 1e6,
              off.back().step_std(2) * 1e6);
  EXPECT_NEAR(before, 3e-6, 3 * off.back().step_std(2) + 0.3e-6);
  const std::vector<ServoIteration> home = iterate(2, moveTo(0), &parity);
  const ServoIteration& last = home.back();
  std::printf("2 pairs after the move to the goal: %+.3f um (std %.3f um)\n", last.filtered_depth_error * 1e6,
              last.step_std(2) * 1e6);
  EXPECT_NEAR(last.filtered_depth_error, 0, 3 * last.step_std(2));
}

}  // namespace
}  // namespace semvs
