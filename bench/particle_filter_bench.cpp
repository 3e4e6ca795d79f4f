// One update of the depth particle filter (target: <= 0.2 ms for 1000 particles on one core): predict,
// weigh by the sharpness, estimate, and the systematic resampling when the ESS drops below N/2, on a
// sample moving +-60 um about focus at 10 um/s with the focus wobble, as in the regression test on the
// simulated SEM; the observations are the focus curve plus noise (the frame itself is not part of the
// update). Also the focus-curve fit of a 33-frame sweep.
#include "semvs/tracking/particle_filter_depth.hpp"

#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

namespace {

constexpr double kW = 5e-3, kWidth = 30e-6, kNoise = 2.5;

semvs::FocusCurve bell() {
  const double w2 = kWidth * kWidth;
  // G = 1000 + 500 w^2 / ((x - W)^2 + w^2), the sim sweep's shape at 1000x in the sweep's coordinate.
  return semvs::FocusCurve::fromCoefficients({1000 * (kW * kW + w2) + 500 * w2, -2000 * kW, 1000},
                                             {kW * kW + w2, -2 * kW});
}

void BM_ParticleFilterUpdate(benchmark::State& state) {
  semvs::DepthObservationModel model;
  model.curve = bell();
  model.focus_coordinate = kW;
  model.sigma = kNoise;
  semvs::DepthFilterOptions options;
  options.particles = static_cast<int>(state.range(0));
  options.initial_depth = kW;
  semvs::ParticleFilterDepth pf(model, options);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> normal(0, kNoise);
  const double dt = 0.22, omega = 10e-6 / 60e-6, wobble = 8e-6;
  long k = 0, resampled = 0;
  for (auto _ : state) {
    state.PauseTiming();
    const double t = static_cast<double>(k) * dt;
    const double z = kW + 60e-6 * std::cos(omega * t);
    const double w = kW + (k % 2 ? -wobble : wobble);
    const double g = model.predict(w - z) + normal(rng);
    state.ResumeTiming();
    const semvs::DepthEstimate& e = pf.update(g, w, k == 0 ? 0 : dt);
    benchmark::DoNotOptimize(e);
    resampled += e.resampled;
    ++k;
  }
  state.counters["resampled_fraction"] = static_cast<double>(resampled) / static_cast<double>(k);
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_ParticleFilterUpdate)->Arg(100)->Arg(1000)->Arg(10000)->Unit(benchmark::kMicrosecond);

void BM_FocusCurveFit33(benchmark::State& state) {
  const semvs::FocusCurve c = bell();
  std::mt19937_64 rng(5);
  std::normal_distribution<double> normal(0, kNoise);
  std::vector<double> x, g;
  for (int i = -16; i <= 16; ++i) {
    x.push_back(kW + i * 8.3e-6);
    g.push_back(c.evaluate(x.back()) + normal(rng));
  }
  for (auto _ : state) benchmark::DoNotOptimize(semvs::fitFocusCurve(x, g));
}
BENCHMARK(BM_FocusCurveFit33)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
