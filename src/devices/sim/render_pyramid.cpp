#include "semvs/devices/sim/render_pyramid.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <string>

namespace semvs {

namespace {
// Background texels around level 0: enough for the pyrDown kernels of the first levels to see the
// background instead of reflected texture. Coarser levels (used only for blurs of tens of pixels) see a
// slightly reflected edge.
constexpr int kMargin = 64;
}  // namespace

double TexturePyramid::variance(int k) const {
  const double t0 = pixel_size, tk = texel(k);
  return t0 * t0 * (std::pow(4.0, k) - 1.0) / 3.0 + (tk * tk - t0 * t0) / 6.0;
}

TexturePyramid TexturePyramid::build(const cv::Mat& grey, double pixel_size, double background,
                                     int min_size) {
  if (grey.empty() || grey.channels() != 1 || (grey.depth() != CV_8U && grey.depth() != CV_32F))
    throw Error("TexturePyramid: expected a non-empty single-channel 8-bit or float image");
  if (!(pixel_size > 0) || !std::isfinite(pixel_size))
    throw Error("TexturePyramid: pixel_size must be positive metres, got " + std::to_string(pixel_size));
  TexturePyramid p;
  p.pixel_size = pixel_size;
  p.background = background;
  cv::Mat f;
  grey.convertTo(f, CV_32F, grey.depth() == CV_8U ? 1.0 / 255.0 : 1.0);
  cv::Mat level0;
  cv::copyMakeBorder(f, level0, kMargin, kMargin, kMargin, kMargin, cv::BORDER_CONSTANT,
                     cv::Scalar(background));
  p.x0 = (-kMargin + 0.5 - grey.cols / 2.0) * pixel_size;
  p.y0 = -(-kMargin + 0.5 - grey.rows / 2.0) * pixel_size;
  p.levels.push_back(level0);
  while (std::min(p.levels.back().cols, p.levels.back().rows) / 2 >= min_size && p.levels.size() < 12) {
    cv::Mat next;
    cv::pyrDown(p.levels.back(), next);
    p.levels.push_back(next);
  }
  for (const cv::Mat& L : p.levels) {
    p.levels8.emplace_back();
    L.convertTo(p.levels8.back(), CV_8U, 255.0);
  }
  return p;
}

}  // namespace semvs
