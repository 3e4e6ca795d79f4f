#include "semvs/io/plot.hpp"
#include "test_support.hpp"

#include <opencv2/imgcodecs.hpp>

#include <gtest/gtest.h>

#include <cmath>

namespace semvs {
namespace {

TEST(Plot, DrawsTheSeriesInsideTheAxes) {
  PlotSeries s;
  s.label = "parabola";
  for (int i = -50; i <= 50; ++i) {
    s.x.push_back(i);
    s.y.push_back(i * i);
  }
  s.color = cv::Scalar(255, 0, 0);
  PlotOptions o;
  o.title = "y = x^2";
  o.x_label = "x";
  o.y_label = "y";
  const cv::Mat img = renderPlot({s}, o);
  ASSERT_EQ(img.cols, o.width);
  ASSERT_EQ(img.rows, o.height);
  // The minimum of the parabola is at the bottom centre of the plot area: blue pixels there, none at the
  // top centre, and blue pixels at both top corners of the area.
  auto blueIn = [&](cv::Rect r) {
    int n = 0;
    for (int y = r.y; y < r.y + r.height; ++y)
      for (int x = r.x; x < r.x + r.width; ++x) {
        const cv::Vec3b p = img.at<cv::Vec3b>(y, x);
        n += p[0] > 200 && p[1] < 80 && p[2] < 80;
      }
    return n;
  };
  const int cx = 90 + (o.width - 110) / 2;
  EXPECT_GT(blueIn({cx - 10, o.height - 60 - 60, 20, 50}), 0);
  EXPECT_EQ(blueIn({cx - 10, 60, 20, 60}), 0);
  EXPECT_GT(blueIn({90, 45, 40, 60}), 0);
  EXPECT_GT(blueIn({o.width - 20 - 40, 45, 40, 60}), 0);
  cv::imwrite(test::scratchDirectory("Plot") + "/parabola.png", img);
}

TEST(Plot, LogAxisSkipsNonPositiveValues) {
  PlotSeries s{"decay", {0, 1, 2, 3}, {1, 0.1, 0.0, 0.001}};
  PlotOptions o;
  o.log_y = true;
  const cv::Mat img = renderPlot({s}, o);
  EXPECT_FALSE(img.empty());
}

}  // namespace
}  // namespace semvs
