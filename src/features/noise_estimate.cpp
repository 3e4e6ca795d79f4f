#include "semvs/features/noise_estimate.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>

namespace semvs {

double frameNoiseStdSingle(const cv::Mat& image, const cv::Rect& roi) {
  if (image.channels() != 1 || (image.depth() != CV_8U && image.depth() != CV_32F))
    throw Error("frameNoiseStdSingle: expected an 8-bit or float single-channel image");
  const cv::Mat region = roi.area() > 0 ? image(roi & cv::Rect(0, 0, image.cols, image.rows)) : image;
  if (region.cols < 3 || region.rows < 3) throw Error("frameNoiseStdSingle: region smaller than 3x3");
  cv::Mat f;
  region.convertTo(f, CV_32F);
  const cv::Mat kernel = (cv::Mat_<float>(3, 3) << 1, -2, 1, -2, 4, -2, 1, -2, 1);
  cv::Mat r;
  cv::filter2D(f, r, CV_32F, kernel);
  // The interior only: the filter's border rows are extrapolated, not measured.
  const cv::Mat inner = r(cv::Rect(1, 1, r.cols - 2, r.rows - 2));
  return std::sqrt(M_PI / 2.0) / 6.0 * cv::norm(inner, cv::NORM_L1) / static_cast<double>(inner.total());
}

}  // namespace semvs
