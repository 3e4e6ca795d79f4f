// acquireDesired's depth response (docs/servo.md, "Stop rules from the measured uncertainty"): scanned in
// rounds of one frame per working distance, and only while the level the servo will pick needs them. On
// gold one round of W + 2 wobble, W and W - 2 wobble measures the response; a faint texture gets every
// round. The frames are counted at the microscope.
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/forwarding_microscope.hpp"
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

TEST(DepthResponse, StopOptionsAreChecked) {
  HybridServoOptions o;
  o.response_stop_snr = 3;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("response_stop_snr"), std::string::npos);
  o = HybridServoOptions();
  o.response_stop_goal_std = 0;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("response_stop_goal_std"), std::string::npos);
}

}  // namespace
}  // namespace semvs
