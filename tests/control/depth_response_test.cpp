// acquireDesired's depth response (docs/servo.md, "Stop rules from the measured uncertainty"): scanned in
// rounds of one frame per working distance, and only while the level the servo will pick needs them. On
// gold one round of W + 2 wobble, W and W - 2 wobble measures the response; a faint texture gets every
// round. The frames are counted at the microscope.
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/forwarding_microscope.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"
#include "texture_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace semvs {
namespace {

// Counts the frames scanned through it.
class CountingMicroscope : public ForwardingMicroscope {
 public:
  using ForwardingMicroscope::ForwardingMicroscope;
  Status acquire(Frame* frame) override {
    ++frames;
    return inner_.acquire(frame);
  }
  int frames = 0;
};

struct Acquired {
  DesiredView view;
  int frames = 0;  // scanned in all, references included
};

Acquired acquireOn(const Scene& base, const HybridServoOptions& o) {
  Scene scene = base;
  scene.stage.initial_pose = scene.stage.desired_pose;
  Simulation sim = makeSimulation(scene);
  CountingMicroscope sem(*sim.sem);
  Acquired a;
  const Status st = acquireDesired(sem, o, 8, sim.sampleInSem(sim.clock->now()), &a.view);
  EXPECT_TRUE(st.isOk()) << st.toString();
  a.frames = sem.frames;
  return a;
}

Scene defaultScene() {
  return loadScene(test::dataPath("scenes/default.yaml"));
}

TEST(DepthResponse, OnGoldOneRoundOfThreeFramesMeasuresTheResponse) {
  const HybridServoOptions o;
  const Acquired a = acquireOn(defaultScene(), o);
  // 8 references per side, then W + 2 wobble, W, W - 2 wobble once (before: 24 frames at each of five).
  EXPECT_EQ(a.frames, 16 + 3);
  EXPECT_EQ(a.view.response_frames, 3);
  ASSERT_EQ(a.view.levels.size(), 3u);
  // Level 0, the one gold's f^ is least noisy on, has its response to at least response_stop_snr of its
  // std, and its goal f^* within response_stop_goal_std: what the rounds stop on.
  const DesiredView::LevelSharpness& l0 = a.view.levels[0];
  EXPECT_EQ(l0.frames_plus, 8);
  EXPECT_EQ(l0.frames_minus, 8);
  EXPECT_LT(l0.response, 0);
  EXPECT_GE(-l0.response, o.response_stop_snr * l0.response_std);
  const double pair_std = std::hypot(l0.G_plus_std, l0.G_minus_std) / -l0.response;
  EXPECT_LE(pair_std / std::sqrt(2.0) * std::sqrt(2.0 / 8), o.response_stop_goal_std);
}

TEST(DepthResponse, OnALowContrastTextureEveryRoundScansAllFiveWorkingDistances) {
  HybridServoOptions o;
  o.depth_response_frames = 3;  // the cap, kept small: every round is taken
  o.adapt_scan_speed = false;   // at the scene's scan speed only (the slower scan: ScanSpeed below)
  const Acquired a = acquireOn(test::withBankTexture(defaultScene(), "low_contrast"), o);
  // The first round scans W + 2 wobble, W, W - 2 wobble (the references are at W +- wobble); no level's
  // response stands out of the noise there, so the next two take all five working distances.
  EXPECT_EQ(a.view.response_frames, 3 + 2 * 5);
  EXPECT_EQ(a.frames, 16 + 3 + 2 * 5);
  for (const DesiredView::LevelSharpness& l : a.view.levels) EXPECT_EQ(l.frames_plus, 8 + 2);
}

TEST(DepthResponse, WithoutTheAdaptiveStopEveryDistanceGetsTheCap) {
  HybridServoOptions o;
  o.adaptive_response_frames = false;
  o.depth_response_frames = 2;
  const Acquired a = acquireOn(defaultScene(), o);
  EXPECT_EQ(a.view.response_frames, 2 * 5);
  EXPECT_EQ(a.frames, 16 + 2 * 5);
  EXPECT_EQ(a.view.levels[0].frames_plus, 8 + 2);
}

// The scan speed from the sample (HybridServoOptions::adapt_scan_speed; docs/servo.md, "A faint sample: a
// slower scan"). The rounds are capped low to keep the test short: the pair std is then a rougher figure.
HybridServoOptions fewRounds() {
  HybridServoOptions o;
  o.depth_response_frames = 8;
  o.max_goal_frames = 16;
  return o;
}

TEST(ScanSpeed, ALowContrastTextureIsTakenAgainAtASlowerScanWhoseDepthPairStdMeetsTheTarget) {
  const HybridServoOptions o = fewRounds();
  Scene scene = test::withBankTexture(defaultScene(), "low_contrast");
  scene.stage.initial_pose = scene.stage.desired_pose;
  Simulation sim = makeSimulation(scene);
  DesiredView view;
  const double t0 = sim.clock->now();
  ASSERT_TRUE(acquireDesired(*sim.sem, o, 8, sim.sampleInSem(t0), &view).isOk());
  // The view's time on the microscope's clock, every speed and probe included (minutes at speed 8).
  EXPECT_NEAR(view.acquisition_time, sim.clock->now() - t0, 0.02 * (sim.clock->now() - t0));
  EXPECT_GT(view.acquisition_time, 16 * 5.0);
  const auto& trials = view.scan_speed_trials;
  ASSERT_GE(trials.size(), 2u);
  // At the scene's speed 2 the frame noise (34.7 grey levels) swamps the texture's (std 8): the depth pair
  // std is above the target (about 30 um over the full rounds; a rough figure over these few).
  EXPECT_EQ(trials.front().scan_speed, 2);
  EXPECT_GT(trials.front().pair_depth_std, o.target_depth_pair_std);
  for (std::size_t i = 1; i < trials.size(); ++i) {
    EXPECT_GT(trials[i].scan_speed, trials[i - 1].scan_speed);
    EXPECT_LT(trials[i].frame_noise_std, trials[i - 1].frame_noise_std);
  }
  // The view returned is the last one: measured, within the target, and the microscope is left at its speed.
  EXPECT_TRUE(trials.back().response_measured);
  EXPECT_LE(trials.back().pair_depth_std, o.target_depth_pair_std);
  EXPECT_EQ(view.scan_speed, trials.back().scan_speed);
  EXPECT_EQ(sim.sem->scanSpeed(), view.scan_speed);
  // The frame noise measured from two references agrees with the simulator's table at both ends (5 %).
  EXPECT_NEAR(trials.front().frame_noise_std, 34.67, 0.05 * 34.67);
}

TEST(ScanSpeed, GoldStaysAtTheMicroscopesSpeedWithoutAProbeFrame) {
  const Acquired a = acquireOn(defaultScene(), HybridServoOptions());
  ASSERT_EQ(a.view.scan_speed_trials.size(), 1u);
  EXPECT_EQ(a.view.scan_speed, 2);
  EXPECT_LT(a.view.scan_speed_trials[0].pair_depth_std, 0.5e-6);
  EXPECT_EQ(a.frames, 16 + 3);  // as OnGoldOneRoundOfThreeFramesMeasuresTheResponse: nothing added
}

TEST(ScanSpeed, WithoutAdaptationALowContrastTextureKeepsTheScenesSpeed) {
  HybridServoOptions o = fewRounds();
  o.adapt_scan_speed = false;
  const Acquired a = acquireOn(test::withBankTexture(defaultScene(), "low_contrast"), o);
  ASSERT_EQ(a.view.scan_speed_trials.size(), 1u);
  EXPECT_EQ(a.view.scan_speed, 2);
}

// A lab's driver without a scan-speed setting.
class FixedSpeedMicroscope : public ForwardingMicroscope {
 public:
  using ForwardingMicroscope::ForwardingMicroscope;
  Status setScanSpeed(int) override { return Status(StatusCode::kNotSupported, "no scan speed setting"); }
};

TEST(ScanSpeed, AMicroscopeThatCannotSetItsSpeedKeepsItAndTheViewIsTaken) {
  Scene scene = test::withBankTexture(defaultScene(), "low_contrast");
  scene.stage.initial_pose = scene.stage.desired_pose;
  Simulation sim = makeSimulation(scene);
  FixedSpeedMicroscope sem(*sim.sem);
  DesiredView view;
  const Status st = acquireDesired(sem, fewRounds(), 8, sim.sampleInSem(sim.clock->now()), &view);
  ASSERT_TRUE(st.isOk()) << st.toString();
  ASSERT_EQ(view.scan_speed_trials.size(), 1u);
  EXPECT_EQ(view.scan_speed, 2);
}

TEST(ScanSpeed, NoSlowerThanSlowestScanSpeed) {
  HybridServoOptions o = fewRounds();
  o.slowest_scan_speed = 4;
  const Acquired a = acquireOn(test::withBankTexture(defaultScene(), "low_contrast"), o);
  EXPECT_EQ(a.view.scan_speed, 4);
  EXPECT_GT(a.view.scan_speed_trials.back().pair_depth_std, o.target_depth_pair_std);  // and says so
}

TEST(ScanSpeed, TheServoScansAtTheDesiredViewsSpeed) {
  Scene scene = defaultScene();
  scene.stage.initial_pose = scene.stage.desired_pose;
  Simulation sim = makeSimulation(scene);
  DesiredView view;
  ASSERT_TRUE(
      acquireDesired(*sim.sem, HybridServoOptions(), 8, sim.sampleInSem(sim.clock->now()), &view).isOk());
  view.scan_speed = 5;  // as if the sample had asked for it
  HybridServoOptions o;
  o.max_iterations = 2;
  HybridServo servo(*sim.sem, *sim.stage, sim.cMf, sim.sem->parallelCamera(),
                    beamModelFromSettings(scene.sem), o);
  servo.setDesired(view);
  const ServoSummary s = servo.run();
  EXPECT_EQ(sim.sem->scanSpeed(), 5) << s.brief();
  EXPECT_GT(s.end_time - s.start_time, 1.0);  // two frames of 1.4 s, not of 0.22 s
}

TEST(DepthResponse, StopOptionsAreChecked) {
  HybridServoOptions o;
  o.response_stop_snr = 3;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("response_stop_snr"), std::string::npos);
  o = HybridServoOptions();
  o.response_stop_goal_std = 0;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("response_stop_goal_std"), std::string::npos);
  o = HybridServoOptions();
  o.target_depth_pair_std = 0;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("target_depth_pair_std"), std::string::npos);
  o = HybridServoOptions();
  o.slowest_scan_speed = 9;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("slowest_scan_speed"), std::string::npos);
  o = HybridServoOptions();
  o.max_residual_ratio = 0.9;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("max_residual_ratio"), std::string::npos);
  o = HybridServoOptions();
  o.drift_gain = 0.6;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("drift_gain"), std::string::npos);
}

}  // namespace
}  // namespace semvs
