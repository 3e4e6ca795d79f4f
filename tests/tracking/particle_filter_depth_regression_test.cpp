// Depth by particle filter on the simulated SEM (default scene's SEM and gold texture, 1000x, scan speed 2:
// 4.55 Hz, Table 1 noise): the focus curve is fitted to a focus sweep of the sample at rest, then the sample
// moves along the beam on a sine of +-60 um about the focus plane with a 10 um/s peak speed (the SmarPod
// driven through MovingSampleMicroscope), and the filter tracks its depth from the gradient energy of each
// frame, the frames scanned alternately at W0 + delta and W0 - delta (the focus wobble).
// Targets: depth RMS after the first 10 frames <= DOF/8; the side of focus right from the 6th frame after
// each crossing of the focus plane on (every frame after the 10th counted otherwise).
#include "semvs/tracking/particle_filter_depth.hpp"

#include "semvs/devices/sample_motion.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/features/sharpness.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>

namespace semvs {
namespace {

Scene trackingScene(double stage_z, uint64_t seed) {
  Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  scene.sem.seed = seed;
  scene.stage.initial_pose = StagePose{};
  scene.stage.initial_pose.z = stage_z;
  return scene;
}

double sharpnessOf(const Frame& frame) {
  return gradientEnergy(asMat(frame.image));
}

// The sweep: the sample at rest in the focus plane (stage pose zero), working distance +-4 DOF in DOF/4
// steps, one frame each.
FocusCurveFit sweepAndFit(uint64_t seed) {
  Simulation sim = makeSimulation(trackingScene(0, seed));
  const double dof = sim.scene.sem.depthOfField(), w0 = sim.scene.sem.working_distance;
  std::vector<double> w, g;
  Frame frame;
  for (int i = -16; i <= 16; ++i) {
    EXPECT_TRUE(sim.sem->setWorkingDistance(w0 + i * dof / 4));
    EXPECT_TRUE(sim.sem->acquire(&frame));
    w.push_back(frame.working_distance);
    g.push_back(sharpnessOf(frame));
  }
  return fitFocusCurve(w, g);
}

struct TrackResult {
  double rms = 0, max_abs = 0;  // depth error after the first 10 frames, metres
  int frames = 0, crossings = 0;
  int wrong_side = 0;      // counted frames (see the file's comment) with the wrong side
  int worst_side_lag = 0;  // frames after a crossing until the estimate's side is right for good
  double dof = 0;
  double ms_per_update = 0;
};

TrackResult track(double wobble, int frames, uint64_t seed) {
  const FocusCurveFit fit = sweepAndFit(seed);
  std::printf("  sweep fit: %s\n", fit.summary().c_str());
  // Centred on the focus plane: the sine starts at the lower end (stage z = -60 um).
  constexpr double kAmplitude = 60e-6, kSpeed = 10e-6;
  const double period = 2 * M_PI * kAmplitude / kSpeed;
  Simulation sim = makeSimulation(trackingScene(-kAmplitude, seed + 100));
  SampleMotion motion = parseSampleMotion("sine:axis=z,max_speed=10e-6,period=" + std::to_string(period));
  MovingSampleMicroscope microscope(*sim.sem, *sim.stage, motion, sim.clock);
  const double w0 = sim.scene.sem.working_distance;

  DepthFilterOptions options;
  options.initial_depth = w0;
  options.initial_range = 100e-6;
  ParticleFilterDepth pf(DepthObservationModel::fromFit(fit), options);

  TrackResult r;
  r.dof = sim.scene.sem.depthOfField();
  double sum2 = 0, t_prev = 0, update_seconds = 0;
  int counted = 0, last_crossing = -1000, right_since = 0;
  bool previous_truth_below = false;
  Frame frame;
  for (int k = 0; k < frames; ++k) {
    const double w = w0 + (k % 2 ? -wobble : wobble);
    EXPECT_TRUE(microscope.setWorkingDistance(w));
    EXPECT_TRUE(microscope.acquire(&frame));
    const double t = 0.5 * (frame.scan_start + frame.timestamp);
    const double g = sharpnessOf(frame);
    const auto start = std::chrono::steady_clock::now();
    const DepthEstimate e = pf.update(g, frame.working_distance, k == 0 ? 0 : t - t_prev);
    update_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    t_prev = t;
    const double truth = sim.sem->sampleFocusDistance(t);
    const bool truth_below = truth < w0, estimate_below = e.depth < w0;
    if (k > 0 && truth_below != previous_truth_below) {
      ++r.crossings;
      last_crossing = k;
      right_since = -1;
    }
    previous_truth_below = truth_below;
    if (truth_below != estimate_below) {
      right_since = -1;
      if (k >= 10 && k > last_crossing + 5) ++r.wrong_side;
    } else if (right_since < 0) {
      right_since = k;
    }
    if (last_crossing >= 0 && right_since >= 0)
      r.worst_side_lag = std::max(r.worst_side_lag, right_since - last_crossing);
    if (k >= 10) {
      const double err = e.depth - truth;
      sum2 += err * err;
      r.max_abs = std::max(r.max_abs, std::abs(err));
      ++counted;
    }
    if (k % 20 == 0 || std::getenv("SEMVS_TRACE_FILTER"))
      std::printf("    frame %3d t %6.2f s: truth %+7.2f um, estimate %+7.2f +- %5.2f um, v %+6.2f um/s%s\n",
                  k, t, (truth - w0) * 1e6, (e.depth - w0) * 1e6, e.depth_std * 1e6, e.velocity * 1e6,
                  e.resampled ? " R" : "");
  }
  r.frames = frames;
  r.rms = std::sqrt(sum2 / counted);
  r.ms_per_update = 1e3 * update_seconds / frames;
  std::printf(
      "  wobble %.1f um, %d frames: depth rms %.2f um (DOF/8 = %.2f um), max %.2f um; %d crossings, worst "
      "side lag %d frames, %d counted frames on the wrong side; %.3f ms per update\n",
      wobble * 1e6, frames, r.rms * 1e6, r.dof / 8 * 1e6, r.max_abs * 1e6, r.crossings, r.worst_side_lag,
      r.wrong_side, r.ms_per_update);
  return r;
}

// 1.3 periods of the 37.7 s sine at 4.55 Hz: three crossings of the focus plane, both directions.
constexpr int kFrames = 230;

TEST(DepthParticleFilterOnSim, SineThroughFocusDepthRmsWithinDofOver8AndSideRightWithin5Frames) {
  const TrackResult r = track(8e-6, kFrames, 1);
  EXPECT_GE(r.crossings, 3);
  EXPECT_LE(r.rms, r.dof / 8);
  EXPECT_EQ(r.wrong_side, 0);
  EXPECT_LE(r.worst_side_lag, 5);
}

}  // namespace
}  // namespace semvs
