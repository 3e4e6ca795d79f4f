// A steady-state iteration of the hybrid servo allocates nothing: every heap allocation of the program is
// counted (operator new, and the C allocator that OpenCV's cv::fastMalloc and ViSP's vpMatrix use, interposed
// over glibc's as bench/servo_bench does), and one iteration of each rung after the warm-up must add none.
// SEMVS_TRACE_ALLOCATIONS=1 prints a backtrace of every counted allocation (to find a new one).
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/devices/stage_prediction.hpp"
#include "semvs/features/defocus.hpp"
#include "semvs/features/photometric.hpp"
#include "semvs/features/sharpness.hpp"
#include "semvs/io/scene.hpp"

#include "sanitizer.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <execinfo.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <new>
#include <string>

namespace {
std::atomic<long> g_allocations{0};
std::atomic<bool> g_counting{false};
thread_local bool t_in_trace = false;

[[maybe_unused]] void counted() {  // unused where a sanitizer owns the allocator
  if (!g_counting.load(std::memory_order_relaxed)) return;
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  static const bool trace = std::getenv("SEMVS_TRACE_ALLOCATIONS") != nullptr;
  if (trace && !t_in_trace) {
    t_in_trace = true;
    void* frames[32];
    const int n = backtrace(frames, 32);
    const char line[] = "--- allocation\n";
    (void)!write(2, line, sizeof line - 1);
    backtrace_symbols_fd(frames, n, 2);
    t_in_trace = false;
  }
}
}  // namespace

// A sanitizer replaces the allocator itself: interposing malloc on top of it crashes the program, so the
// allocations are counted in the normal build only and these tests skip under a sanitizer.
#if SEMVS_TEST_UNDER_SANITIZER
#define SEMVS_COUNTING_ALLOCATIONS 0
#else
#define SEMVS_COUNTING_ALLOCATIONS 1
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);

void* malloc(std::size_t n) {
  counted();
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t m) {
  counted();
  return __libc_calloc(n, m);
}
void* realloc(void* p, std::size_t n) {
  counted();
  return __libc_realloc(p, n);
}
void* memalign(std::size_t a, std::size_t n) {
  counted();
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
#endif  // SEMVS_COUNTING_ALLOCATIONS

namespace semvs {
namespace {

// Allocations made while f runs.
template <class F>
long allocationsOf(F&& f) {
  const long before = g_allocations.load();
  g_counting.store(true);
  f();
  g_counting.store(false);
  return g_allocations.load() - before;
}

// The bench's scene: desired frames at the desired pose, current frames a little away from it.
struct ServoAllocation : ::testing::Test {
  Simulation sim;
  std::unique_ptr<HybridServo> servo;
  Frame plus, minus;
  StagePose pose;

  void SetUp() override {
    Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
    scene.stage.initial_pose = scene.stage.desired_pose;
    sim = makeSimulation(scene);
    HybridServoOptions o;
    DesiredView d;
    ASSERT_TRUE(acquireDesired(*sim.sem, o, 2, sim.sampleInSem(sim.clock->now()), &d).isOk());
    const CameraModel camera = sim.sem->parallelCamera();
    servo = std::make_unique<HybridServo>(*sim.sem, *sim.stage, sim.cMf, camera,
                                          beamModelFromSettings(scene.sem), o);
    servo->setDesired(d);
    StagePose p = scene.stage.desired_pose;
    p.x += 0.5e-6, p.y -= 0.3e-6, p.z += 3e-6, p.rz_deg += 0.2;
    ASSERT_TRUE(sim.stage->move(p).isOk());
    ASSERT_TRUE(sim.sem->setWorkingDistance(d.working_distance + d.wobble).isOk());
    ASSERT_TRUE(sim.sem->acquire(&plus).isOk());
    ASSERT_TRUE(sim.sem->setWorkingDistance(d.working_distance - d.wobble).isOk());
    ASSERT_TRUE(sim.sem->acquire(&minus).isOk());
    ASSERT_TRUE(sim.stage->getPose(&pose).isOk());
  }
};

// Every rung of the default pyramid: the coarse ones (levels 2 and 1, smoothed, the mean gradient) build the
// frame's pyramid and blur it; the finest is where a run spends most of its iterations and what
// bench/servo_bench times first.
TEST_F(ServoAllocation, EveryRungIterationAllocatesNothing) {
  if (!SEMVS_COUNTING_ALLOCATIONS)
    GTEST_SKIP() << "a sanitizer replaces the allocator: counted in the normal build";
  const cv::Mat p = asMat(plus.image), m = asMat(minus.image);
  const auto& pyramid = servo->options().pyramid;
  ASSERT_EQ(pyramid.size(), 3u) << "the default pyramid has three rungs";
  for (int rung = 0; rung < static_cast<int>(pyramid.size()); ++rung) {
    SCOPED_TRACE("rung " + std::to_string(rung) + ", level " +
                 std::to_string(pyramid[static_cast<std::size_t>(rung)].level));
    ServoIteration it;
    // Warm-up: the first pair on a rung sizes its buffers.
    servo->fineStep(p, +1, rung, pose, &it);
    servo->fineStep(m, -1, rung, pose, &it);
    const long allocations = allocationsOf([&] {
      servo->fineStep(p, +1, rung, pose, &it);
      servo->fineStep(m, -1, rung, pose, &it);
    });
    EXPECT_EQ(allocations, 0) << "allocations in one wobble pair (two iterations)";
    EXPECT_TRUE(it.command.allFinite());
    EXPECT_TRUE(std::isfinite(it.focus_error));
  }
}

TEST_F(ServoAllocation, StageLimitPredictionAllocatesNothing) {
  if (!SEMVS_COUNTING_ALLOCATIONS)
    GTEST_SKIP() << "a sanitizer replaces the allocator: counted in the normal build";
  Vector6d xi;
  xi << 1e-6, -2e-6, 0.5e-6, 1e-4, -2e-4, 3e-4;
  const StageLimits limits = sim.stage->limits();
  StagePose next;
  bool inside = false;
  const long allocations = allocationsOf([&] {
    next = predictPose(pose, xi, 0.3, sim.stage->pivotMode());
    inside = limits.contains(next);
  });
  EXPECT_EQ(allocations, 0);
  EXPECT_TRUE(inside);
}

// The smoothing keeps its buffers: a repeated call on a same-size image with the same kernel allocates
// nothing, for kernels within the AVX2 passes' 64 taps and beyond them (129 and 255 taps, wider than the
// image's height; before, a kernel over 127 taps allocated its row pointers on every row), 8-bit and float.
TEST(SmoothingAllocation, ARepeatedSmoothingAllocatesNothingAtAnyKernelWidth) {
  if (!SEMVS_COUNTING_ALLOCATIONS)
    GTEST_SKIP() << "a sanitizer replaces the allocator: counted in the normal build";
  cv::Mat bytes(50, 600, CV_8UC1), floats;
  cv::randu(bytes, 0, 255);
  bytes.convertTo(floats, CV_32F);
  for (int taps : {9, 129, 255}) {
    const std::vector<float> k(static_cast<std::size_t>(taps), 1.0f / static_cast<float>(taps));
    for (const cv::Mat* image : {&bytes, &floats}) {
      cv::Mat tmp, out;
      separableSmooth(*image, k.data(), taps, &tmp, &out);  // sizes the buffers
      EXPECT_EQ(allocationsOf([&] { separableSmooth(*image, k.data(), taps, &tmp, &out); }), 0)
          << taps << " taps, " << (image == &bytes ? "8-bit" : "float");
    }
  }
}

// The photometric feature's coarse-rung pass (mean gradient, smoothing) allocates nothing after its first
// frame, at the servo's smoothing and at a smoothing whose kernel exceeds 127 taps (sigma 20 px: 161).
TEST(SmoothingAllocation, PhotometricAccumulateAllocatesNothingAfterItsFirstFrame) {
  if (!SEMVS_COUNTING_ALLOCATIONS)
    GTEST_SKIP() << "a sanitizer replaces the allocator: counted in the normal build";
  cv::Mat desired(200, 300, CV_8UC1), current(200, 300, CV_8UC1);
  cv::randu(desired, 0, 255);
  cv::randu(current, 0, 255);
  CameraModel cam;
  cam.kind = CameraModelKind::kParallel;
  cam.px = cam.py = 9e6, cam.u0 = 149.5, cam.v0 = 99.5, cam.width = 300, cam.height = 200;
  for (double sigma : {1.0, 20.0}) {
    PhotometricOptions o;
    o.gradient = GradientSource::kMean;
    o.smoothing_sigma = sigma;
    const PhotometricReference ref(desired, cam, DepthPlane{5e-3, 0, 0}, o);
    PhotometricNormalEquations eq;
    ref.accumulate(current, &eq);
    EXPECT_EQ(allocationsOf([&] { ref.accumulate(current, &eq); }), 0) << "sigma " << sigma;
    EXPECT_TRUE(eq.JtJ.allFinite());
  }
}

}  // namespace
}  // namespace semvs
