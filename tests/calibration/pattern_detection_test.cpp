// Pattern detection never lets an OpenCV exception out: a view it cannot handle gets a one-line reason.
#include "semvs/calibration/pattern_detection.hpp"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>

namespace semvs {
namespace {

// A grey-and-alpha image (two channels) made findChessboardCornersSB throw its multi-line assertion text.
TEST(PatternDetection, TwoChannelImageIsDetectedWithoutAnOpenCVException) {
  PatternSpec spec;
  spec.cols = 5;
  spec.rows = 4;
  const cv::Mat grey_alpha(120, 160, CV_8UC2, cv::Scalar(200, 255));
  PatternDetection d;
  ASSERT_NO_THROW(d = detectPattern(grey_alpha, spec));
  EXPECT_FALSE(d.found);
  EXPECT_EQ(d.width, 160);
  EXPECT_NE(d.reason.find("pattern not found"), std::string::npos) << d.reason;
  EXPECT_EQ(d.reason.find('\n'), std::string::npos) << d.reason;
}

}  // namespace
}  // namespace semvs
