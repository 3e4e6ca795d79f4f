// The renderer's arithmetic stays defined for any blur: the kernel is bounded for a huge or NaN variance,
// and the simulated SEM refuses pixel scales whose products would overflow.
#include "devices/sim/render_plane.hpp"
#include "semvs/core/clock.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sim/sample_texture.hpp"
#include "semvs/devices/sim/simulated_sem.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace semvs {
namespace {

TEST(RenderBounds, KernelOfAHugeOrNanVarianceIsBoundedAndNormalised) {
  const size_t max_taps = 2 * static_cast<size_t>(std::ceil(3.5 * PlaneRenderer::kMaxSigmaPixels) + 1) + 1;
  for (const double variance :
       {1e30, std::numeric_limits<double>::infinity(), std::numeric_limits<double>::quiet_NaN(), -1.0}) {
    std::vector<float> k;
    PlaneRenderer::varianceKernel(variance, &k);
    ASSERT_FALSE(k.empty()) << variance;
    EXPECT_LE(k.size(), max_taps) << variance;
    double sum = 0;
    for (float w : k) {
      EXPECT_TRUE(std::isfinite(w)) << variance;
      sum += w;
    }
    EXPECT_NEAR(sum, 1.0, 1e-5) << variance;
  }
}

TEST(RenderBounds, SimulatedSemRefusesPixelScalesThatOverflow) {
  SemSettings s;
  s.px = s.py = 1e308;
  auto clock = std::make_shared<SimulatedClock>();
  const auto texture = makeRasterTexture(cv::Mat(64, 64, CV_8UC1, cv::Scalar(128)), 1e-7);
  try {
    SimulatedSem sem(s, texture, clock, [](double) { return vpHomogeneousMatrix(0, 0, 5e-3, 0, 0, 0); });
    FAIL() << "px = 1e308 was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("sem.px, py (pixels per metre on the sample) must be in [1, 1e12]"),
              std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace semvs
