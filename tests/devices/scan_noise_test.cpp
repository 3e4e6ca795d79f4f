// SemScanNoise, the simulated SEM's scan noise for frames rendered outside the simulator: Table 1's std for
// the scan speed on a mid-grey frame, new noise on every call, the same for the same seed, bad input named.
#include "semvs/devices/sim/scan_noise.hpp"
#include "semvs/devices/sim/simulated_sem.hpp"

#include "test_support.hpp"

#include <gtest/gtest.h>

namespace semvs {
namespace {

TEST(SemScanNoise, MidGreyFrameHasTheScanSpeedsNoiseStd) {
  const cv::Mat clean(480, 640, CV_32FC1, cv::Scalar(127.5));
  for (int speed : {1, 3, 6}) {
    SemScanNoise noise(speed, 5);
    const cv::Mat frame = noise.apply(clean);
    ASSERT_EQ(frame.type(), CV_8UC1);
    cv::Scalar mean, std;
    cv::meanStdDev(frame, mean, std);
    EXPECT_NEAR(std[0], scanNoiseStd(speed), 0.03 * scanNoiseStd(speed)) << "speed " << speed;
    EXPECT_NEAR(mean[0], 127.5, 0.5);
    EXPECT_DOUBLE_EQ(noise.noiseStd(), scanNoiseStd(speed));
  }
}

TEST(SemScanNoise, EachCallDrawsNewNoiseAndASeedRepeatsIt) {
  const cv::Mat clean(64, 64, CV_32FC1, cv::Scalar(100));
  SemScanNoise a(3, 9), b(3, 9);
  const cv::Mat a1 = a.apply(clean), a2 = a.apply(clean), b1 = b.apply(clean);
  EXPECT_GT(cv::norm(a1, a2, cv::NORM_L1), 0);
  EXPECT_EQ(cv::norm(a1, b1, cv::NORM_L1), 0);
}

TEST(SemScanNoise, BadSpeedScaleOrFrameIsRefusedInOneLine) {
  EXPECT_NE(test::errorOf([] { SemScanNoise(9, 1); }).find("scanNoiseStd"), std::string::npos);
  EXPECT_EQ(test::errorOf([] { SemScanNoise(3, 1, -1); }),
            "SemScanNoise: noise_scale: expected a finite factor >= 0");
  SemScanNoise n(3, 1);
  EXPECT_EQ(test::errorOf([&] { n.apply(cv::Mat(4, 4, CV_8UC1)); }),
            "SemScanNoise: expected a non-empty CV_32F frame");
}

}  // namespace
}  // namespace semvs
