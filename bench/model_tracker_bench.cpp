// CAD-model edge tracking: tracking cycles per second with about 500 control points over two telecentric
// views (0.15 px/um, a 2.2 x 1.8 x 1.4 mm box), and per-frame time on ViSP's mbt/cube sequence against ViSP
// 3.5's vpMbEdgeTracker configured from the sequence's cube.xml, in the same run.
//   taskset -c 1 build/bench/model_tracker_bench
#include "model_scene.hpp"
#include "semvs/tracking/model_tracker.hpp"

#include <visp3/core/vpExponentialMap.h>
#include <visp3/core/vpImageConvert.h>
#include <visp3/io/vpImageIo.h>
#include <visp3/mbt/vpMbEdgeTracker.h>

#include <benchmark/benchmark.h>
#include <Eigen/Geometry>

#include <cstdio>
#include <fstream>

namespace semvs {
namespace {

void BM_TrackCycleTwoTelecentricViews(benchmark::State& state) {
  const CaoModel m = test::box(2.2e-3, 1.8e-3, 1.4e-3);
  const std::vector<TrackingCamera> cams{test::telecentric(45, 0, 0.15e6),
                                         test::telecentric(45, 110, 0.15e6)};
  const vpHomogeneousMatrix truth(20e-6, -10e-6, 5e-6, vpMath::rad(4), vpMath::rad(-3), vpMath::rad(20));
  const std::vector<cv::Mat> images = test::renderViews(m, cams, truth, 8, 0);
  vpColVector xi(6);
  xi[0] = 3e-6;
  xi[4] = vpMath::rad(0.1);
  const vpHomogeneousMatrix start = vpExponentialMap::direct(xi) * truth;
  const ModelTracker tracker(m, cams);
  ModelTrackResult r;
  for (auto _ : state) {
    r = tracker.track(images, start);
    benchmark::DoNotOptimize(r.wMo);
  }
  int points = 0;
  for (const auto& v : r.views) points += static_cast<int>(v.points.size());
  state.counters["control_points"] = points;
  state.counters["matched"] = r.matched;
  state.counters["iterations"] = r.iterations;
  state.counters["cycles_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_TrackCycleTwoTelecentricViews)->Unit(benchmark::kMicrosecond);

const std::string kDir = "/usr/share/visp-images-data/ViSP-images/mbt/";

struct CubeSequence {
  std::vector<vpImage<unsigned char>> visp;
  std::vector<cv::Mat> frames;
  vpHomogeneousMatrix cMo0;
};

const CubeSequence& cubeSequence() {
  static const CubeSequence seq = [] {
    CubeSequence s;
    for (int i = 0;; ++i) {
      char name[64];
      std::snprintf(name, sizeof name, "cube/image%04d.pgm", i);
      if (!std::ifstream(kDir + name).good()) break;
      s.visp.emplace_back();
      vpImageIo::read(s.visp.back(), kDir + name);
      cv::Mat m;
      vpImageConvert::convert(s.visp.back(), m);
      s.frames.push_back(m);
    }
    std::ifstream in(kDir + "cube.0.pos");
    vpPoseVector p;
    for (int k = 0; k < 6; ++k) in >> p[k];
    s.cMo0 = vpHomogeneousMatrix(p);
    return s;
  }();
  return seq;
}

// One benchmark iteration is one frame; the sequence restarts from its first frame and pose at the end.
// cube_config: the configuration of model_tracker_cube_regression_test (cube.xml's step, range and appear
// angle, ViSP's contrast choice, and the previous cycle's result), else the default options without the
// previous result.
void cubeSequenceModelTracker(benchmark::State& state, bool cube_config) {
  const CubeSequence& seq = cubeSequence();
  vpMbEdgeTracker config;
  config.loadConfigFile(kDir + "cube.xml", false);
  vpCameraParameters cam;
  config.getCameraParameters(cam);
  ModelTrackerOptions options;
  if (cube_config) {
    options.sample_step_px = 4;
    options.search_range_px = 7;
    options.face_appear_deg = 65;
    options.prefer_similar_contrast = true;
  }
  const ModelTracker tracker(loadCaoModel(kDir + "cube.cao"),
                             {TrackingCamera{PerspectiveProjection::fromVisp(cam), vpHomogeneousMatrix()}},
                             options);
  std::size_t i = 0;
  vpHomogeneousMatrix cMo = seq.cMo0;
  ModelTrackResult r;
  for (auto _ : state) {
    if (i == seq.frames.size()) {
      i = 0;
      cMo = seq.cMo0;
    }
    r = tracker.track({seq.frames[i]}, cMo, cube_config && i > 0 ? &r : nullptr);
    cMo = r.wMo;
    ++i;
  }
  state.counters["frames_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

void BM_CubeSequenceModelTracker(benchmark::State& state) {
  cubeSequenceModelTracker(state, true);
}
BENCHMARK(BM_CubeSequenceModelTracker)->Unit(benchmark::kMicrosecond);

void BM_CubeSequenceModelTrackerDefaults(benchmark::State& state) {
  cubeSequenceModelTracker(state, false);
}
BENCHMARK(BM_CubeSequenceModelTrackerDefaults)->Unit(benchmark::kMicrosecond);

void BM_CubeSequenceVispMbEdgeTracker(benchmark::State& state) {
  const CubeSequence& seq = cubeSequence();
  vpMbEdgeTracker tracker;
  tracker.loadConfigFile(kDir + "cube.xml", false);
  tracker.loadModel(kDir + "cube.cao");
  tracker.setDisplayFeatures(false);
  std::size_t i = 0;
  for (auto _ : state) {
    if (i == seq.frames.size()) i = 0;
    if (i == 0) {
      state.PauseTiming();
      tracker.initFromPose(seq.visp[0], seq.cMo0);
      state.ResumeTiming();
    }
    tracker.track(seq.visp[i++]);
  }
  state.counters["frames_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_CubeSequenceVispMbEdgeTracker)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace semvs

BENCHMARK_MAIN();
