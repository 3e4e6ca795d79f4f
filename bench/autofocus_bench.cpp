// The dynamic autofocus's per-frame compute on a 1024x768 8-bit frame (target: <= 1 ms on one core): the
// frame's sharpness (the paper's normalized variance, the improved variant's Tenengrad) plus the
// algorithm's update, paper and improved variants. The frame is
// built once; the loop allocates nothing.
#include "semvs/autofocus/dynamic_autofocus.hpp"
#include "semvs/features/sharpness.hpp"

#include <benchmark/benchmark.h>

#include <random>

namespace {

vpImage<unsigned char> frame1024x768() {
  vpImage<unsigned char> img(768, 1024);
  std::mt19937 rng(1);
  for (unsigned i = 0; i < img.getSize(); ++i) img.bitmap[i] = static_cast<unsigned char>(rng() & 0xff);
  return img;
}

void perFrame(benchmark::State& state, const semvs::DynamicAutofocusOptions& options) {
  const vpImage<unsigned char> img = frame1024x768();
  semvs::DynamicAutofocus af(options);
  af.start(5e-3, 33.3e-6, 1e-3, 50e-3, 0.0);
  const cv::Mat m = semvs::asMat(img);
  double t = 0;
  for (auto _ : state) {
    const double s = semvs::dynamicSharpness(options, m);
    t += 0.22;
    benchmark::DoNotOptimize(af.update(s, t, t + 0.11));
  }
  state.SetItemsProcessed(state.iterations());
}

void BM_DynamicPerFramePaper(benchmark::State& state) {
  perFrame(state, semvs::paperOptions());
}
void BM_DynamicPerFrameImproved(benchmark::State& state) {
  perFrame(state, semvs::improvedOptions());
}
void BM_NormalizedVariance1024x768(benchmark::State& state) {
  const vpImage<unsigned char> img = frame1024x768();
  for (auto _ : state) benchmark::DoNotOptimize(semvs::normalizedVariance(img));
}

void BM_NormalizedTenengrad1024x768(benchmark::State& state) {
  const vpImage<unsigned char> img = frame1024x768();
  const cv::Mat m = semvs::asMat(img);
  for (auto _ : state) benchmark::DoNotOptimize(semvs::normalizedTenengrad(m));
}

BENCHMARK(BM_DynamicPerFramePaper)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_DynamicPerFrameImproved)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_NormalizedVariance1024x768)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_NormalizedTenengrad1024x768)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
