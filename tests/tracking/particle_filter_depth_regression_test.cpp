// Depth by particle filter on the simulated SEM (default scene's SEM and gold texture, 1000x, scan speed 2:
// 4.55 Hz, Table 1 noise): the focus curve is fitted to a focus sweep of the sample at rest, then the sample
// moves along the beam on a sine of +-60 um about the focus plane with a 10 um/s peak speed (the SmarPod
// driven through MovingSampleMicroscope), and the filter tracks its depth from the gradient energy of each
// frame, the frames scanned alternately at W0 + delta and W0 - delta (the focus wobble).
// Targets: depth RMS after the first 10 frames <= DOF/8 (the scene's DOF); the side of focus (nearer or
// farther than W0) right in every frame after the 10th that is more than 5 frames from a crossing of the
// focus plane, and wrong in at most 5 of the 11 frames around each crossing.
#include "semvs/tracking/particle_filter_depth.hpp"

#include "semvs/devices/sample_motion.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/features/sharpness.hpp"
#include "semvs/io/plot.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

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
FocusCurveFit sweepAndFit(uint64_t seed, std::vector<double>* w_out, std::vector<double>* g_out) {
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
  *w_out = w;
  *g_out = g;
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

// The sweep with its fit, and the tracked depth against the truth, as PNG in the test's scratch folder.
void writePlots(const FocusCurveFit& fit, const std::vector<double>& w, const std::vector<double>& g,
                const std::vector<PlotSeries>& tracking, double dof) {
  const std::string dir = test::scratchDirectory("tracking");
  PlotSeries samples{"gradient energy of the frames", {}, g};
  samples.markers = true;
  samples.line = false;
  PlotSeries curve{"fitted G(W)", {}, {}};
  for (double x : w) samples.x.push_back((x - fit.peak) * 1e6);
  for (int i = 0; i <= 400; ++i) {
    const double x = w.front() + (w.back() - w.front()) * i / 400;
    curve.x.push_back((x - fit.peak) * 1e6);
    curve.y.push_back(fit.curve.evaluate(x));
  }
  PlotOptions sweep_options;
  sweep_options.title = "focus sweep, 1000x, scan speed 2: fit rms " + std::to_string(fit.rms).substr(0, 4);
  sweep_options.x_label = "working distance - peak (um)";
  sweep_options.y_label = "G";
  savePlot(dir + "/sweep_fit.png", {samples, curve}, sweep_options);
  PlotOptions track_options;
  track_options.title = "depth by particle filter, sine +-60 um at 10 um/s";
  track_options.x_label = "time (s)";
  track_options.y_label = "focus distance - W0 (um)";
  track_options.h_lines = {-dof / 2 * 1e6, dof / 2 * 1e6};
  savePlot(dir + "/tracking.png", tracking, track_options);
  std::printf("  plots: %s/sweep_fit.png, tracking.png\n", dir.c_str());
}

// The side of focus of each frame (the sample nearer or farther than W0) against the truth's: a frame within
// 5 frames of a crossing of the focus plane counts for that crossing's lag, any other after the 10th must
// be right.
void scoreSides(const std::vector<bool>& truth_below, const std::vector<bool>& estimate_below,
                TrackResult* r) {
  const int n = static_cast<int>(truth_below.size());
  std::vector<int> crossings;
  for (int k = 1; k < n; ++k)
    if (truth_below[k] != truth_below[k - 1]) crossings.push_back(k);
  r->crossings = static_cast<int>(crossings.size());
  for (int k = 10; k < n; ++k) {
    bool near_crossing = false;
    for (int c : crossings) near_crossing = near_crossing || std::abs(k - c) <= 5;
    if (!near_crossing && truth_below[k] != estimate_below[k]) ++r->wrong_side;
  }
  for (int c : crossings) {
    int wrong = 0;
    for (int k = std::max(0, c - 5); k <= std::min(n - 1, c + 5); ++k)
      wrong += truth_below[k] != estimate_below[k];
    r->worst_side_lag = std::max(r->worst_side_lag, wrong);
  }
}

// Knobs for the figures of docs/depth-particle-filter.md: SEMVS_TRACKING_SEED (scene seed), _WOBBLE (um),
// _PARTICLES; the defaults are the test's case.
double knob(const char* name, double fallback) {
  const char* v = std::getenv(name);
  return v ? std::atof(v) : fallback;
}

TrackResult track(double wobble, int frames, uint64_t seed, int particles) {
  std::vector<double> sweep_w, sweep_g;
  const FocusCurveFit fit = sweepAndFit(seed, &sweep_w, &sweep_g);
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
  options.particles = particles;
  ParticleFilterDepth pf(DepthObservationModel::fromFit(fit), options);

  TrackResult r;
  r.dof = sim.scene.sem.depthOfField();
  double sum2 = 0, t_prev = 0, update_seconds = 0;
  int counted = 0;
  std::vector<bool> truth_below(frames), estimate_below(frames);
  PlotSeries truth_series{"true focus distance - W0 (um)", {}, {}}, estimate_series{"estimate (um)", {}, {}};
  PlotSeries low{"estimate - 2 std", {}, {}}, high{"estimate + 2 std", {}, {}};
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
    truth_below[k] = truth < w0;
    estimate_below[k] = e.depth < w0;
    for (PlotSeries* series : {&truth_series, &estimate_series, &low, &high}) series->x.push_back(t);
    truth_series.y.push_back((truth - w0) * 1e6);
    estimate_series.y.push_back((e.depth - w0) * 1e6);
    low.y.push_back((e.depth - 2 * e.depth_std - w0) * 1e6);
    high.y.push_back((e.depth + 2 * e.depth_std - w0) * 1e6);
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
  writePlots(fit, sweep_w, sweep_g, {truth_series, estimate_series, low, high}, r.dof);
  scoreSides(truth_below, estimate_below, &r);
  r.rms = std::sqrt(sum2 / counted);
  r.ms_per_update = 1e3 * update_seconds / frames;
  std::printf(
      "  wobble %.1f um, %d frames: depth rms %.2f um (DOF/8 = %.2f um), max %.2f um; %d crossings, side "
      "wrong in at most %d of the 11 frames around a crossing, %d other frames on the wrong side; %.3f ms "
      "per update\n",
      wobble * 1e6, frames, r.rms * 1e6, r.dof / 8 * 1e6, r.max_abs * 1e6, r.crossings, r.worst_side_lag,
      r.wrong_side, r.ms_per_update);
  return r;
}

// 1.3 periods of the 37.7 s sine at 4.55 Hz: three crossings of the focus plane, both directions.
constexpr int kFrames = 230;

TEST(DepthParticleFilterOnSim, SineThroughFocusDepthRmsWithinDofOver8AndSideRightWithin5Frames) {
  const TrackResult r = track(1e-6 * knob("SEMVS_TRACKING_WOBBLE", 8), kFrames,
                              static_cast<uint64_t>(knob("SEMVS_TRACKING_SEED", 1)),
                              static_cast<int>(knob("SEMVS_TRACKING_PARTICLES", 1000)));
  EXPECT_GE(r.crossings, 3);
  EXPECT_LE(r.rms, r.dof / 8);
  EXPECT_EQ(r.wrong_side, 0);
  EXPECT_LE(r.worst_side_lag, 5);
}

}  // namespace
}  // namespace semvs
