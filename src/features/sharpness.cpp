#include "semvs/features/sharpness.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/imgproc.hpp>

#include <string>

namespace semvs {
namespace {

cv::Mat regionAsFloat(const cv::Mat& image, const cv::Rect& roi) {
  if (image.empty()) throw Error("sharpness: empty image");
  if (image.channels() != 1) throw Error("sharpness: expected a single-channel image");
  const cv::Rect r = roi.area() > 0 ? (roi & cv::Rect(0, 0, image.cols, image.rows))
                                    : cv::Rect(0, 0, image.cols, image.rows);
  if (r.area() <= 0) throw Error("sharpness: the region does not overlap the image");
  cv::Mat f;
  image(r).convertTo(f, CV_32F);
  return f;
}

double meanOfSquares(const cv::Mat& m) {
  return cv::sum(m.mul(m))[0] / static_cast<double>(m.total());
}

}  // namespace

const char* toString(SharpnessMeasure m) {
  switch (m) {
    case SharpnessMeasure::kGradientEnergy:
      return "gradient_energy";
    case SharpnessMeasure::kNormalizedVariance:
      return "normalized_variance";
    case SharpnessMeasure::kTenengrad:
      return "tenengrad";
    case SharpnessMeasure::kLaplacianEnergy:
      return "laplacian";
    case SharpnessMeasure::kBrenner:
      return "brenner";
  }
  return "?";
}

SharpnessMeasure sharpnessMeasureFromString(const std::string& name) {
  for (SharpnessMeasure m :
       {SharpnessMeasure::kGradientEnergy, SharpnessMeasure::kNormalizedVariance,
        SharpnessMeasure::kTenengrad, SharpnessMeasure::kLaplacianEnergy, SharpnessMeasure::kBrenner})
    if (name == toString(m)) return m;
  throw Error("sharpness measure '" + name +
              "': expected gradient_energy, normalized_variance, tenengrad, laplacian or brenner");
}

double gradientEnergy(const cv::Mat& image, const cv::Rect& roi) {
  const cv::Mat f = regionAsFloat(image, roi);
  if (f.cols < 3 || f.rows < 3) throw Error("gradientEnergy: region smaller than 3x3");
  // Central differences on the interior: (I(x+1) - I(x-1)) / 2.
  const cv::Mat ix =
      (f(cv::Rect(2, 1, f.cols - 2, f.rows - 2)) - f(cv::Rect(0, 1, f.cols - 2, f.rows - 2))) * 0.5;
  const cv::Mat iy =
      (f(cv::Rect(1, 2, f.cols - 2, f.rows - 2)) - f(cv::Rect(1, 0, f.cols - 2, f.rows - 2))) * 0.5;
  return meanOfSquares(ix) + meanOfSquares(iy);
}

double normalizedVariance(const cv::Mat& image, const cv::Rect& roi) {
  const cv::Mat f = regionAsFloat(image, roi);
  cv::Scalar mean, stddev;
  cv::meanStdDev(f, mean, stddev);
  if (mean[0] <= 0) return 0.0;
  return stddev[0] * stddev[0] / mean[0];
}

double tenengrad(const cv::Mat& image, const cv::Rect& roi) {
  const cv::Mat f = regionAsFloat(image, roi);
  cv::Mat gx, gy;
  cv::Sobel(f, gx, CV_32F, 1, 0, 3);
  cv::Sobel(f, gy, CV_32F, 0, 1, 3);
  return meanOfSquares(gx) + meanOfSquares(gy);
}

double laplacianEnergy(const cv::Mat& image, const cv::Rect& roi) {
  const cv::Mat f = regionAsFloat(image, roi);
  cv::Mat lap;
  cv::Laplacian(f, lap, CV_32F, 1);
  return meanOfSquares(lap);
}

double brenner(const cv::Mat& image, const cv::Rect& roi) {
  const cv::Mat f = regionAsFloat(image, roi);
  if (f.cols < 3) throw Error("brenner: region narrower than 3 pixels");
  const cv::Mat d = f(cv::Rect(2, 0, f.cols - 2, f.rows)) - f(cv::Rect(0, 0, f.cols - 2, f.rows));
  return meanOfSquares(d);
}

double sharpness(SharpnessMeasure m, const cv::Mat& image, const cv::Rect& roi) {
  switch (m) {
    case SharpnessMeasure::kGradientEnergy:
      return gradientEnergy(image, roi);
    case SharpnessMeasure::kNormalizedVariance:
      return normalizedVariance(image, roi);
    case SharpnessMeasure::kTenengrad:
      return tenengrad(image, roi);
    case SharpnessMeasure::kLaplacianEnergy:
      return laplacianEnergy(image, roi);
    case SharpnessMeasure::kBrenner:
      return brenner(image, roi);
  }
  return 0.0;
}

cv::Mat asMat(const vpImage<unsigned char>& image) {
  return cv::Mat(static_cast<int>(image.getHeight()), static_cast<int>(image.getWidth()), CV_8UC1,
                 const_cast<unsigned char*>(image.bitmap));
}

}  // namespace semvs
