// Calibration speed: 20 views of 63 points with the full distortion model must solve in <= 0.5 s
// (linear start, Levenberg-Marquardt refinement and covariance together).
#include "semvs/calibration/calibrator.hpp"
#include "semvs/core/pose.hpp"

#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

namespace {

semvs::CalibrationProblem makeProblem(int views, bool parallel) {
  semvs::CalibrationProblem p;
  p.width = 1024;
  p.height = 768;
  const double M = 2000;
  const double px = parallel ? 0.00895e6 * M : 0.00895e6 * 50 * 0.02, py = px * 1.01;
  const double spacing = 0.7 * 1024 / 8 / (parallel ? px : px / 0.02);
  for (int j = 0; j < 7; ++j)
    for (int i = 0; i < 9; ++i) p.object_points.emplace_back((i - 4) * spacing, -(j - 3) * spacing, 0);
  const semvs::Distortion d{-3.67e-9, 0.033, -1.28e-6, 2.79e-6};
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 0.1);
  for (int v = 0; v < views; ++v) {
    const double tilt = semvs::deg2rad(8.0 * (v % 4) / 3.0), dir = semvs::deg2rad(std::fmod(37.0 * v, 90.0));
    Eigen::Matrix3d R = semvs::rotationFromXyzFixed(tilt * std::cos(dir), tilt * std::sin(dir),
                                                    semvs::deg2rad(40.0 * v / (views - 1)));
    Eigen::Matrix3d flip = Eigen::Vector3d(1, -1, -1).asDiagonal();
    R = flip * R;
    semvs::CalibrationView view;
    view.name = "view" + std::to_string(v);
    for (const auto& X : p.object_points) {
      const Eigen::Vector3d cX = R * X + Eigen::Vector3d(0, 0, parallel ? 5e-3 : 0.02);
      const Eigen::Vector2d ab = parallel ? Eigen::Vector2d(px * cX.x(), py * cX.y())
                                          : Eigen::Vector2d(px * cX.x() / cX.z(), py * cX.y() / cX.z());
      const double ey = noise(rng), ex = noise(rng);  // y first, as GCC ordered the two arguments
      view.points.push_back(Eigen::Vector2d(511.5, 383.5) + d.apply(ab) + Eigen::Vector2d(ex, ey));
    }
    p.views.push_back(view);
  }
  return p;
}

void BM_FullDistortion20x63(benchmark::State& state) {
  const bool parallel = state.range(0) == 1;
  const semvs::CalibrationProblem problem = makeProblem(20, parallel);
  semvs::CalibrationOptions options;
  options.model = parallel ? semvs::CameraModelKind::kParallel : semvs::CameraModelKind::kPerspective;
  options.distortion = semvs::DistortionModel::kFull;
  double rms = 0;
  int iterations = 0;
  for (auto _ : state) {
    const semvs::CalibrationResult r = semvs::calibrate(problem, options);
    rms = r.rms_px;
    iterations = r.summary.iterations;
    benchmark::DoNotOptimize(r.px);
  }
  state.counters["rms_px"] = rms;
  state.counters["lm_iterations"] = iterations;
  state.SetLabel(parallel ? "parallel" : "perspective");
}
BENCHMARK(BM_FullDistortion20x63)->Arg(1)->Arg(0)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
