// One frame of template tracking with a 256x256 template: semvs's TemplateTracker (rotation, translation and
// the relative blur) against ViSP 3.5's vpTemplateTrackerSSDInverseCompositional with vpTemplateTrackerWarpRT
// (pyramidal, 2 levels to full resolution, every template pixel), on the same frames in the same run:
// ViSP's Klimt image moved 0.6 px and 0.1 deg between frames, back and forth over 16 frames.
// Run: taskset -c 1 build/bench/template_tracker_bench

#include "semvs/tracking/template_tracker.hpp"

#include <benchmark/benchmark.h>
#include <visp3/core/vpImageConvert.h>
#include <visp3/tt/vpTemplateTrackerSSDInverseCompositional.h>
#include <visp3/tt/vpTemplateTrackerWarpRT.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <stdexcept>
#include <vector>

namespace {

constexpr int kFrames = 16;
const cv::Rect kRect(128, 128, 256, 256);

struct Sequence {
  std::vector<cv::Mat> frames;
  std::vector<vpImage<unsigned char>> visp;
};

const Sequence& sequence() {
  static const Sequence s = [] {
    cv::Mat klimt =
        cv::imread("/usr/share/visp-images-data/ViSP-images/Klimt/Klimt.pgm", cv::IMREAD_GRAYSCALE);
    if (klimt.empty()) throw std::runtime_error("cannot read ViSP's Klimt.pgm");
    cv::Mat base;
    cv::resize(klimt, base, cv::Size(512, 512), 0, 0, cv::INTER_AREA);
    Sequence seq;
    for (int k = 0; k < kFrames; ++k) {
      const cv::Mat M = cv::getRotationMatrix2D(cv::Point2f(255.5f, 255.5f), 0.1 * k, 1.0) +
                        (cv::Mat_<double>(2, 3) << 0, 0, 0.6 * k, 0, 0, -0.4 * k);
      cv::Mat frame;
      cv::warpAffine(base, frame, M, base.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
      seq.frames.push_back(frame);
      vpImage<unsigned char> v;
      vpImageConvert::convert(frame, v);
      seq.visp.push_back(v);
    }
    return seq;
  }();
  return s;
}

// 0, 1, .., 15, 14, .., 1, 0, 1, ..: consecutive frames are always one step apart.
int pingPong(long i) {
  const long period = 2 * (kFrames - 1);
  const long j = i % period;
  return static_cast<int>(j < kFrames ? j : period - j);
}

void BM_SemvsTemplateTracker(benchmark::State& state) {
  const Sequence& seq = sequence();
  semvs::TemplateTracker tracker;
  tracker.initialize(seq.frames[0], kRect);
  long i = 1;
  int lost = 0;
  long steps = 0, fine = 0, frames = 0;
  for (auto _ : state) {
    const semvs::TrackResult r = tracker.track(seq.frames[pingPong(i++)]);
    lost += !r.ok();
    steps += r.iterations;
    fine += r.fine_iterations;
    ++frames;
    benchmark::DoNotOptimize(r.warp.tx);
  }
  state.counters["lost"] = lost;
  state.counters["steps"] = static_cast<double>(steps) / frames;
  state.counters["fine_steps"] = static_cast<double>(fine) / frames;
}
BENCHMARK(BM_SemvsTemplateTracker)->Unit(benchmark::kMillisecond);

void BM_SemvsTemplateTrackerNoBlur(benchmark::State& state) {
  const Sequence& seq = sequence();
  semvs::TemplateTrackerOptions o;
  o.estimate_blur = false;
  semvs::TemplateTracker tracker(o);
  tracker.initialize(seq.frames[0], kRect);
  long i = 1;
  for (auto _ : state) benchmark::DoNotOptimize(tracker.track(seq.frames[pingPong(i++)]).warp.tx);
}
BENCHMARK(BM_SemvsTemplateTrackerNoBlur)->Unit(benchmark::kMillisecond);

void BM_VispTemplateTrackerSSDInverseCompositionalRT(benchmark::State& state) {
  const Sequence& seq = sequence();
  vpTemplateTrackerWarpRT warp;
  vpTemplateTrackerSSDInverseCompositional tracker(&warp);
  tracker.setSampling(1, 1);
  tracker.setLambda(0.001);
  tracker.setIterationMax(200);
  tracker.setPyramidal(2, 0);
  const vpImagePoint a(kRect.y, kRect.x), b(kRect.y, kRect.x + kRect.width - 1),
      c(kRect.y + kRect.height - 1, kRect.x + kRect.width - 1), d(kRect.y + kRect.height - 1, kRect.x);
  tracker.initFromPoints(seq.visp[0], {a, b, c, a, c, d});
  long i = 1;
  for (auto _ : state) {
    tracker.track(seq.visp[pingPong(i++)]);
    benchmark::DoNotOptimize(tracker.getp());
  }
}
BENCHMARK(BM_VispTemplateTrackerSSDInverseCompositionalRT)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
