// One hybrid servo iteration (features + law) on a 1024x768 frame of the simulated SEM, beside ViSP 3.5's
// photometric example on the same images: vpFeatureLuminance::buildFrom + interaction + the LM step
// (H = (mu diag(L^T L) + L^T L)^-1, v = -lambda H L^T e), on every rung of the default pyramid. Prints the
// ratio of each rung to ViSP, and counts heap allocations per iteration (operator new and the C allocator,
// replaced in this binary).
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/features/sharpness.hpp"
#include "semvs/io/scene.hpp"

#include <visp3/visual_features/vpFeatureLuminance.h>

#include <benchmark/benchmark.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <new>
#include <string>

namespace {
std::atomic<long> g_allocations{0};
}  // namespace

// Every heap allocation is counted: operator new, and the C allocator that OpenCV's cv::fastMalloc and ViSP's
// vpMatrix use, interposed over glibc's (which stays reachable as __libc_*).
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);

void* malloc(std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t m) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_calloc(n, m);
}
void* realloc(void* p, std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_realloc(p, n);
}
void* memalign(std::size_t a, std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_memalign(a, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) {
  return memalign(a, n);
}
int posix_memalign(void** out, std::size_t a, std::size_t n) {
  void* p = memalign(a, n);
  if (!p) return 12;  // ENOMEM
  *out = p;
  return 0;
}
void free(void* p) {
  __libc_free(p);
}
}

void* operator new(std::size_t n) {
  if (void* p = std::malloc(n ? n : 1)) return p;  // counted in malloc
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) {
  return operator new(n);
}
void operator delete(void* p) noexcept {
  std::free(p);
}
void operator delete[](void* p) noexcept {
  std::free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::size_t) noexcept {
  std::free(p);
}

namespace {

using namespace semvs;

// The default scene: desired frames at the tilted desired pose, and a current frame a little away from it
// (as on the finest rung of a run), acquired with scan-speed-2 noise.
struct Fixture {
  Simulation sim;
  std::unique_ptr<HybridServo> servo;
  Frame frame_plus, frame_minus;
  StagePose pose;
  vpImage<unsigned char> desired8;
  CameraModel camera;

  Fixture() {
    Scene scene = loadScene(std::string(SEMVS_DATA_DIR) + "/scenes/default.yaml");
    scene.stage.initial_pose = scene.stage.desired_pose;
    sim = makeSimulation(scene);
    HybridServoOptions o;
    DesiredView d;
    Status st = acquireDesired(*sim.sem, o, 8, sim.sampleInSem(sim.clock->now()), &d);
    if (!st) throw Error(st.toString());
    camera = sim.sem->parallelCamera();
    servo = std::make_unique<HybridServo>(*sim.sem, *sim.stage, sim.cMf, camera,
                                          beamModelFromSettings(scene.sem), o);
    servo->setDesired(d);
    StagePose p = scene.stage.desired_pose;
    p.x += 0.5e-6, p.y -= 0.3e-6, p.z += 3e-6, p.rz_deg += 0.2;
    st = sim.stage->move(p);
    if (!st) throw Error(st.toString());
    sim.sem->setWorkingDistance(d.working_distance + d.wobble);
    sim.sem->acquire(&frame_plus);
    sim.sem->setWorkingDistance(d.working_distance - d.wobble);
    sim.sem->acquire(&frame_minus);
    sim.stage->getPose(&pose);
    // ViSP's desired image: the averaged reference, rounded to 8 bits.
    desired8.resize(d.image_plus.rows, d.image_plus.cols);
    for (int i = 0; i < d.image_plus.rows; ++i)
      for (int j = 0; j < d.image_plus.cols; ++j)
        desired8[i][j] = cv::saturate_cast<unsigned char>(d.image_plus.at<float>(i, j));
  }
};

Fixture& fixture() {
  static Fixture f;
  return f;
}

// One iteration on the rung given as the argument (0: the coarsest, level 2 of the default pyramid; the
// last: the finest, level 0), with the current frames of the finest rung's neighbourhood on every rung.
void BM_HybridIteration(benchmark::State& state) {
  Fixture& f = fixture();
  const int rung = static_cast<int>(state.range(0));
  const auto& pyramid = f.servo->options().pyramid;
  if (rung >= static_cast<int>(pyramid.size())) {
    state.SkipWithError("no such rung in the default pyramid");
    return;
  }
  state.SetLabel("level " + std::to_string(pyramid[static_cast<std::size_t>(rung)].level));
  const cv::Mat plus = asMat(f.frame_plus.image), minus = asMat(f.frame_minus.image);
  ServoIteration it;
  // Warm up: the first calls size the pyramid buffers.
  f.servo->fineStep(plus, +1, rung, f.pose, &it);
  f.servo->fineStep(minus, -1, rung, f.pose, &it);
  long allocs = 0, iters = 0;
  int parity = +1;
  for (auto _ : state) {
    const long before = g_allocations.load();
    f.servo->fineStep(parity > 0 ? plus : minus, parity, rung, f.pose, &it);
    allocs += g_allocations.load() - before;
    ++iters;
    benchmark::DoNotOptimize(it.command.data());
    parity = -parity;
  }
  state.counters["allocs_per_iter"] = static_cast<double>(allocs) / std::max(1L, iters);
}
BENCHMARK(BM_HybridIteration)->ArgName("rung")->DenseRange(0, 2)->Unit(benchmark::kMillisecond)->MinTime(2.0);

void BM_ViSPLuminanceLM(benchmark::State& state) {
  Fixture& f = fixture();
  // ViSP has no parallel model: its perspective rows with the SEM's pixel scale and Z = W (the example's
  // setup); the work per iteration is what is compared.
  vpCameraParameters cam(f.camera.px * 5e-3, f.camera.py * 5e-3, f.camera.u0, f.camera.v0);
  const double Z = 5e-3;
  vpImage<unsigned char> I = f.frame_plus.image;
  vpFeatureLuminance sI, sId;
  sI.init(I.getHeight(), I.getWidth(), Z);
  sI.setCameraParameters(cam);
  sId.init(I.getHeight(), I.getWidth(), Z);
  sId.setCameraParameters(cam);
  sId.buildFrom(f.desired8);
  vpMatrix L, Hs, diagHs(6, 6), H;
  vpColVector error, e, v;
  const double mu = 0.01, lambda = 30;
  long allocs = 0, iters = 0;
  for (auto _ : state) {
    const long before = g_allocations.load();
    sI.buildFrom(I);
    sI.error(sId, error);
    sI.interaction(L);
    Hs = L.AtA();
    diagHs.eye(6);
    for (unsigned i = 0; i < 6; ++i) diagHs[i][i] = Hs[i][i];
    H = ((mu * diagHs) + Hs).inverseByLU();
    e = H * L.t() * error;
    v = -lambda * e;
    allocs += g_allocations.load() - before;
    ++iters;
    benchmark::DoNotOptimize(v.data);
  }
  state.counters["allocs_per_iter"] = static_cast<double>(allocs) / std::max(1L, iters);
}
BENCHMARK(BM_ViSPLuminanceLM)->Unit(benchmark::kMillisecond)->MinTime(2.0);

// Prints the ratio of the two after the table.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      times_[r.benchmark_name()] = r.GetAdjustedRealTime();
      cpu_[r.benchmark_name()] = r.GetAdjustedCPUTime();
    }
    ConsoleReporter::ReportRuns(runs);
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    const auto b = times_.find("BM_ViSPLuminanceLM/min_time:2.000");
    if (b == times_.end()) return;
    const double cb = cpu_[b->first];
    for (const auto& [name, wall] : times_) {
      if (name.rfind("BM_HybridIteration/", 0) != 0) continue;
      const double ca = cpu_[name];
      std::printf("%s %.3f ms, ViSP buildFrom + interaction + LM step %.1f ms: %.0fx (wall)\n", name.c_str(),
                  wall, b->second, b->second / wall);
      std::printf("%s %.3f ms, ViSP buildFrom + interaction + LM step %.1f ms: %.0fx (CPU)\n", name.c_str(),
                  ca, cb, cb / ca);
    }
  }

 private:
  std::map<std::string, double> times_, cpu_;
};

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::Shutdown();
  return 0;
}
