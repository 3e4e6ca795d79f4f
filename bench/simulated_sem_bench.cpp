// One 1024 x 768 frame of the simulated SEM (gold texture, scan speed 2 noise, defocus in focus, at 1 DOF and
// at 5 DOF), beside ViSP 3.5's vpImageSimulator (bilinear, perspective) plus cv::GaussianBlur at the same
// blur, on one core (cv::setNumThreads(1)).
//   build-sem/bench/simulated_sem_bench

#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulated_sem.hpp"

#include <benchmark/benchmark.h>

#include <visp3/core/vpCameraParameters.h>
#include <visp3/robot/vpImageSimulator.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstring>
#include <memory>

namespace {

using namespace semvs;

const std::string kGold = std::string(SEMVS_DATA_DIR) + "/textures/gold.png";
constexpr double kTexel = 60e-9;
constexpr double kW0 = 5e-3;

// Stage pose zero (docs/frames.md: cMs = Rx(180 deg) at (0, 0, W0)) turned 0.1 rad about z and shifted a
// little.
vpHomogeneousMatrix poseZero() {
  return vpHomogeneousMatrix(0.3e-6, -0.2e-6, kW0, 3.14159265358979, 0, 0) *
         vpHomogeneousMatrix(0, 0, 0, 0, 0, 0.1);
}

std::shared_ptr<const SampleTexture> gold() {
  static auto tex = loadRasterTexture(kGold, kTexel);
  return tex;
}

// Focus error in DOF from the benchmark's argument (0, 1, 5).
void BM_SimulatedSem_Acquire(benchmark::State& state) {
  SemSettings s;  // 1024 x 768, 1000x, speed 2 noise, 16 bands
  auto clock = std::make_shared<SimulatedClock>();
  const vpHomogeneousMatrix cMs = poseZero();
  SimulatedSem sem(s, gold(), clock, [cMs](double) { return cMs; });
  sem.setWorkingDistance(kW0 + state.range(0) * sem.depthOfField());
  Frame f;
  for (auto _ : state) {
    sem.acquire(&f);
    benchmark::DoNotOptimize(f.image.bitmap);
  }
  state.counters["sigma_px"] =
      beamModelFromSettings(sem.settings()).sigmaPixels(state.range(0) * s.depthOfField());
}
BENCHMARK(BM_SimulatedSem_Acquire)->Arg(0)->Arg(1)->Arg(5)->Unit(benchmark::kMillisecond);

// The noise-free render alone, and a sample tilted 8 deg (per-pixel blur ladder) for reference.
void BM_SimulatedSem_RenderNoiseFree(benchmark::State& state) {
  SemSettings s;
  s.drift_speed = 0;
  const vpHomogeneousMatrix cMs = poseZero();
  SimulatedSem sem(s, gold(), std::make_shared<SimulatedClock>(), [cMs](double) { return cMs; });
  sem.setWorkingDistance(kW0 + state.range(0) * sem.depthOfField());
  cv::Mat img;
  for (auto _ : state) {
    sem.renderNoiseFree(cMs, &img);
    benchmark::DoNotOptimize(img.data);
  }
}
BENCHMARK(BM_SimulatedSem_RenderNoiseFree)->Arg(0)->Arg(1)->Arg(5)->Unit(benchmark::kMillisecond);

void BM_SimulatedSem_AcquireTilted8deg(benchmark::State& state) {
  SemSettings s;
  s.aperture = 120e-6;  // DOF 8 um, so that 8 deg spans about +-1 DOF over the field
  const vpHomogeneousMatrix cMs = vpHomogeneousMatrix(0, 0, kW0, 0, 0, 0) *
                                  vpHomogeneousMatrix(0, 0, 0, 3.14159265358979, 0, 0) *
                                  vpHomogeneousMatrix(0, 0, 0, 0, 8 * 3.14159265358979 / 180, 0);
  SimulatedSem sem(s, gold(), std::make_shared<SimulatedClock>(), [cMs](double) { return cMs; });
  Frame f;
  for (auto _ : state) {
    sem.acquire(&f);
    benchmark::DoNotOptimize(f.image.bitmap);
  }
}
BENCHMARK(BM_SimulatedSem_AcquireTilted8deg)->Unit(benchmark::kMillisecond);

// A sample moving during the scan (10 um/s in x and in z, as in Kudryavtsev et al.'s dynamic autofocus):
// every band of lines has its own pose, so 16 renders of 48 lines (plus margins) per frame.
void BM_SimulatedSem_AcquireMoving(benchmark::State& state) {
  SemSettings s;
  auto clock = std::make_shared<SimulatedClock>();
  const vpHomogeneousMatrix cMs = poseZero();
  SimulatedSem sem(s, gold(), clock, [cMs](double t) {
    vpHomogeneousMatrix M = cMs;
    M[0][3] += 10e-6 * t;
    M[2][3] += 10e-6 * std::sin(t);
    return M;
  });
  Frame f;
  for (auto _ : state) {
    sem.acquire(&f);
    benchmark::DoNotOptimize(f.image.bitmap);
  }
}
BENCHMARK(BM_SimulatedSem_AcquireMoving)->Unit(benchmark::kMillisecond);

// ViSP's simulator on the same texture and frame size: a perspective camera far enough (20 mm) that it
// sees the 1000x field, bilinear interpolation, then cv::GaussianBlur with the same sigma.
void BM_VispImageSimulator_GaussianBlur(benchmark::State& state) {
  vpImage<unsigned char> texture;
  {
    const cv::Mat m = cv::imread(kGold, cv::IMREAD_GRAYSCALE);
    texture.resize(m.rows, m.cols);
    std::memcpy(texture.bitmap, m.data, m.total());
  }
  const double half_w = texture.getWidth() * kTexel / 2, half_h = texture.getHeight() * kTexel / 2;
  vpColVector X[4];
  const double corners[4][2] = {{-half_w, -half_h}, {half_w, -half_h}, {half_w, half_h}, {-half_w, half_h}};
  for (int i = 0; i < 4; ++i) {
    X[i].resize(3);
    X[i][0] = corners[i][0];
    X[i][1] = corners[i][1];
    X[i][2] = 0;
  }
  vpImageSimulator sim;
  sim.setInterpolationType(vpImageSimulator::BILINEAR_INTERPOLATION);
  sim.init(texture, X);
  const double D = 20e-3, px = 8970.0 * 1000;
  sim.setCameraPosition(vpHomogeneousMatrix(0.3e-6, -0.2e-6, D, 0, 0, 0.1));
  const vpCameraParameters cam(px * D, px * D, 511.5, 383.5);
  SemSettings s;
  const double dz = state.range(0) * s.depthOfField();
  s.working_distance = kW0 + dz;
  const double sigma = beamModelFromSettings(s).sigmaPixels(dz);
  vpImage<unsigned char> I(768, 1024);
  cv::Mat blurred;
  for (auto _ : state) {
    sim.getImage(I, cam);
    const cv::Mat view(768, 1024, CV_8UC1, I.bitmap);
    cv::GaussianBlur(view, blurred, cv::Size(0, 0), sigma);
    benchmark::DoNotOptimize(blurred.data);
  }
  state.counters["sigma_px"] = sigma;
}
BENCHMARK(BM_VispImageSimulator_GaussianBlur)->Arg(0)->Arg(1)->Arg(5)->Unit(benchmark::kMillisecond);

}  // namespace

int main(int argc, char** argv) {
  cv::setNumThreads(1);  // one core, for the renderer and for the baseline alike
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
