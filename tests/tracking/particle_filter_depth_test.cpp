// The depth particle filter on synthetic sharpness (a known focus curve plus Gaussian noise): convergence on
// a sample at rest, the side of focus with and without the focus wobble, a crossing at constant speed,
// resampling below N/2 only, determinism per seed, the refusals, and no allocation in update().
#include "semvs/tracking/particle_filter_depth.hpp"

#include "sanitizer.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <new>
#include <random>

namespace {
std::atomic<long> g_allocations{0};
std::atomic<bool> g_counting{false};
}  // namespace

// Every operator new of the program is counted while g_counting is set (std::vector and std::string
// allocate through it). Under a sanitizer, which replaces the allocator, the test that counts skips.
#if SEMVS_TEST_UNDER_SANITIZER
#define SEMVS_COUNTING_ALLOCATIONS 0
#else
#define SEMVS_COUNTING_ALLOCATIONS 1
void* operator new(std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept {
  std::free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  std::free(p);
}
#endif

namespace semvs {
namespace {

constexpr double kW = 5e-3;       // nominal working distance, metres
constexpr double kWidth = 30e-6;  // half width of the bell (about a DOF at 1000x)
constexpr double kNoise = 8;      // G units, against a bell 800 high

// G(f) = 100 + 800 w^2 / (f^2 + w^2): the model's coefficients with the curve's coordinate the focus error.
DepthObservationModel model() {
  DepthObservationModel m;
  const double w2 = kWidth * kWidth;
  m.curve = FocusCurve::fromCoefficients({100 * w2 + 800 * w2, 0, 100}, {w2, 0});
  m.focus_coordinate = 0;
  m.sigma = kNoise;
  return m;
}

DepthFilterOptions options(uint64_t seed = 7) {
  DepthFilterOptions o;
  o.particles = 1000;
  o.initial_depth = kW;
  o.initial_range = 120e-6;
  o.seed = seed;
  return o;
}

// The frames of a run: the sample at z(t), frames every dt at W + delta (-1)^k, noisy sharpness.
struct Synthetic {
  std::mt19937_64 rng{99};
  std::normal_distribution<double> normal{0, 1};
  DepthObservationModel m = model();
  double sharpness(double z, double w) { return m.predict(w - z) + kNoise * normal(rng); }
};

TEST(ParticleFilterDepth, ConvergesOnASampleAtRestWithTheWobble) {
  ParticleFilterDepth pf(model(), options());
  Synthetic s;
  const double z = kW - 40e-6, delta = 10e-6;
  DepthEstimate e;
  for (int k = 0; k < 40; ++k) {
    const double w = kW + (k % 2 ? -delta : delta);
    e = pf.update(s.sharpness(z, w), w, 0.22);
  }
  std::printf("  at rest, 40 um off focus: %s (truth %.6e)\n", e.summary().c_str(), z);
  EXPECT_NEAR(e.depth, z, 3e-6);
  EXPECT_LT(e.depth_std, 3e-6);
  EXPECT_GT(pf.probabilityBelow(kW), 0.99);  // the right side: the sample is nearer than the focus plane
}

// Without the wobble the two sides explain the frames equally: which mode survives the resampling is
// chance, so over 20 seeds the side is right about half the time; with the wobble it is right every time.
TEST(ParticleFilterDepth, WithoutTheWobbleTheSideIsChanceWithItAlwaysRight) {
  auto right_sides = [](double delta) {
    int right = 0;
    for (uint64_t seed = 1; seed <= 20; ++seed) {
      ParticleFilterDepth pf(model(), options(seed));
      Synthetic s;
      s.rng.seed(1000 + seed);
      const double z = kW - 40e-6;
      for (int k = 0; k < 40; ++k) {
        const double w = kW + (k % 2 ? -delta : delta);
        pf.update(s.sharpness(z, w), w, 0.22);
      }
      right += pf.probabilityBelow(kW) > 0.5;
    }
    return right;
  };
  const int without = right_sides(0), with = right_sides(10e-6);
  std::printf("  side right in %d of 20 runs without the wobble, %d of 20 with it\n", without, with);
  EXPECT_GE(without, 4);  // binomial(20, 1/2): outside 4 .. 16 with probability 0.003
  EXPECT_LE(without, 16);
  EXPECT_EQ(with, 20);
}

// A sample moving at 10 um/s through focus (the prior knows neither side nor speed): with the wobble the
// side is right before the crossing, the estimate crosses within 5 frames of the truth, and stays right.
TEST(ParticleFilterDepth, SideOfFocusRightWithinFiveFramesOfAConstantSpeedCrossing) {
  ParticleFilterDepth pf(model(), options());
  Synthetic s;
  const double dt = 0.22, speed = 10e-6, delta = 10e-6;
  const double z0 = kW - 80e-6;
  int crossing = -1, wrong_after = 0;
  for (int k = 0; k < 75; ++k) {
    const double t = k * dt;
    const double z = z0 + speed * t;
    const double w = kW + (k % 2 ? -delta : delta);
    const DepthEstimate e = pf.update(s.sharpness(z, w), w, k == 0 ? 0 : dt);
    const bool truth_below = z < kW, estimate_below = e.depth < kW;
    if (crossing < 0 && !truth_below) crossing = k;
    // Before the crossing once the wobble had 20 frames; after it from the 6th frame on.
    const bool counted = (crossing < 0 && k >= 20) || (crossing >= 0 && k >= crossing + 5);
    if (counted && truth_below != estimate_below) ++wrong_after;
  }
  std::printf(
      "  constant speed crossing at frame %d: %d frames on the wrong side outside the 5 after it; final %s\n",
      crossing, wrong_after, pf.estimate().summary().c_str());
  EXPECT_EQ(wrong_after, 0);
  EXPECT_NEAR(pf.estimate().velocity, speed, 2e-6);
}

TEST(ParticleFilterDepth, ResamplesOnlyWhenTheEffectiveSampleSizeDropsBelowHalf) {
  Synthetic s;
  // Very noisy observations: every frame moves the weights little, the ESS stays above N/2 for a while.
  DepthObservationModel vague = model();
  vague.sigma = 2000;
  ParticleFilterDepth calm(vague, options());
  const DepthEstimate first = calm.update(s.sharpness(kW, kW), kW, 0.22);
  EXPECT_GT(first.effective_sample_size, 500);
  EXPECT_FALSE(first.resampled);
  // A sharp observation: the ESS collapses below N/2 and the filter resamples (weights uniform again).
  ParticleFilterDepth sharp(model(), options());
  bool resampled = false;
  for (int k = 0; k < 5 && !resampled; ++k) {
    const DepthEstimate e = sharp.update(s.sharpness(kW - 40e-6, kW), kW, 0.22);
    EXPECT_EQ(e.resampled, e.effective_sample_size < 500) << "frame " << k;
    resampled = e.resampled;
  }
  EXPECT_TRUE(resampled);
}

TEST(ParticleFilterDepth, DeterministicForASeedAndDifferentForAnother) {
  auto run = [](uint64_t seed) {
    ParticleFilterDepth pf(model(), options(seed));
    Synthetic s;
    DepthEstimate e;
    for (int k = 0; k < 20; ++k) {
      const double w = kW + (k % 2 ? -10e-6 : 10e-6);
      e = pf.update(s.sharpness(kW + 30e-6, w), w, 0.22);
    }
    return e;
  };
  const DepthEstimate a = run(3), b = run(3), c = run(4);
  EXPECT_EQ(a.depth, b.depth);
  EXPECT_EQ(a.depth_std, b.depth_std);
  EXPECT_EQ(a.velocity, b.velocity);
  EXPECT_NE(a.depth, c.depth);
  // reset() replays the same sequence.
  ParticleFilterDepth pf(model(), options(3));
  Synthetic s;
  pf.update(s.sharpness(kW, kW), kW, 0.22);
  pf.reset();
  ParticleFilterDepth fresh(model(), options(3));
  Synthetic s2;
  const double g = s2.sharpness(kW, kW);
  EXPECT_EQ(pf.update(g, kW, 0.22).depth, fresh.update(g, kW, 0.22).depth);
}

TEST(ParticleFilterDepth, RefusesBadOptionsModelAndObservations) {
  DepthFilterOptions o = options();
  o.particles = 1;
  EXPECT_EQ(test::errorOf([&] { ParticleFilterDepth(model(), o); }),
            "DepthFilterOptions.particles: expected 2 .. 10000000, got 1");
  o = options();
  o.resample_fraction = 0;
  EXPECT_EQ(test::errorOf([&] { ParticleFilterDepth(model(), o); }),
            "DepthFilterOptions.resample_fraction: expected in (0, 1]");
  DepthObservationModel m = model();
  m.sigma = 0;
  EXPECT_EQ(test::errorOf([&] { ParticleFilterDepth(m, options()); }),
            "DepthObservationModel.sigma: expected finite and > 0 (the observation noise std)");
  ParticleFilterDepth pf(model(), options());
  EXPECT_EQ(test::errorOf([&] { pf.update(std::nan(""), kW, 0.1); }),
            "ParticleFilterDepth::update: sharpness is not finite");
  EXPECT_EQ(test::errorOf([&] { pf.update(100, kW, -1); }),
            "ParticleFilterDepth::update: dt expected finite and >= 0 seconds");
}

TEST(ParticleFilterDepth, UpdateAllocatesNothing) {
#if !SEMVS_COUNTING_ALLOCATIONS
  GTEST_SKIP() << "a sanitizer replaces the allocator";
#else
  ParticleFilterDepth pf(model(), options());
  Synthetic s;
  pf.update(s.sharpness(kW, kW), kW, 0.22);  // warm-up
  std::vector<double> g(50);
  for (double& v : g) v = s.sharpness(kW - 20e-6, kW);
  g_allocations = 0;
  g_counting = true;
  int resampled = 0;
  for (int k = 0; k < 50; ++k) resampled += pf.update(g[k], kW + (k % 2 ? 1e-5 : -1e-5), 0.22).resampled;
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 0);
  EXPECT_GT(resampled, 0);  // the resampling path was taken too
#endif
}

}  // namespace
}  // namespace semvs
