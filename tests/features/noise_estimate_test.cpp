// The single-frame noise estimate (Immerkaer's operator): white Gaussian noise of a known std on smooth grey
// levels is measured within 2 %, whatever the smooth content; the wrong input is an error, not a number.
#include "semvs/features/noise_estimate.hpp"
#include "semvs/core/status.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <cmath>

namespace semvs {
namespace {

// A ramp and a slow sinusoid (locally linear, which the operator cancels) plus white noise of std sigma.
cv::Mat smoothPlusNoise(double sigma, uint64_t seed) {
  cv::Mat f(480, 640, CV_32F);
  for (int v = 0; v < f.rows; ++v)
    for (int u = 0; u < f.cols; ++u)
      f.at<float>(v, u) = static_cast<float>(60 + 0.1 * u + 30 * std::sin(u / 40.0) * std::cos(v / 55.0));
  cv::Mat n(f.size(), CV_32F);
  cv::RNG rng(seed);
  rng.fill(n, cv::RNG::NORMAL, 0.0, sigma);
  return f + n;
}

TEST(NoiseEstimate, WhiteNoiseOnSmoothGreyLevelsIsMeasuredWithinTwoPercent) {
  for (double sigma : {2.0, 10.0, 35.0}) {
    const double e = frameNoiseStdSingle(smoothPlusNoise(sigma, 7));
    EXPECT_NEAR(e / sigma, 1.0, 0.02) << "sigma " << sigma << ": " << e;
  }
}

TEST(NoiseEstimate, AnEightBitFrameAndARegionGiveTheSameNoise) {
  cv::Mat f = smoothPlusNoise(12.0, 3), u8;
  f.convertTo(u8, CV_8U);  // rounding adds 1/12 grey level^2: sqrt(144 + 0.083)
  EXPECT_NEAR(frameNoiseStdSingle(u8) / std::sqrt(144.0 + 1.0 / 12), 1.0, 0.02);
  EXPECT_NEAR(frameNoiseStdSingle(u8, cv::Rect(100, 50, 200, 150)) / 12.0, 1.0, 0.04);
}

TEST(NoiseEstimate, NoiseFreeSmoothGreyLevelsGiveAlmostNothing) {
  cv::Mat f = smoothPlusNoise(0.0, 1);
  EXPECT_LT(frameNoiseStdSingle(f), 0.05);
}

TEST(NoiseEstimate, ATinyRegionOrAColourImageIsAnError) {
  cv::Mat f = smoothPlusNoise(5.0, 2);
  EXPECT_THROW(frameNoiseStdSingle(f, cv::Rect(0, 0, 2, 8)), Error);
  EXPECT_THROW(frameNoiseStdSingle(cv::Mat(20, 20, CV_8UC3, cv::Scalar::all(0))), Error);
  EXPECT_THROW(frameNoiseStdSingle(cv::Mat(20, 20, CV_64F, cv::Scalar::all(0))), Error);
}

}  // namespace
}  // namespace semvs
