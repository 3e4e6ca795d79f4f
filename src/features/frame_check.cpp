#include "semvs/features/frame_check.hpp"

#include "semvs/core/status.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace semvs {

void FrameCheckOptions::validate() const {
  if (!(min_std >= 0) || !std::isfinite(min_std)) throw Error("FrameCheckOptions.min_std must be >= 0");
  if (!(saturated_fraction > 0 && saturated_fraction <= 1))
    throw Error("FrameCheckOptions.saturated_fraction must be in (0, 1]");
}

FrameCheckOptions focusSearchFrameCheck() {
  FrameCheckOptions o;
  o.min_std = 0.5;
  return o;
}

bool frameLost(const cv::Mat& image, const FrameCheckOptions& options, std::string* why) {
  if (image.empty() || image.type() != CV_8UC1) {
    *why = "empty or not an 8-bit frame";
    return true;
  }
  // A sparse look (every 4th pixel of every 4th row) is enough to tell a blank or saturated frame.
  double sum = 0, sum2 = 0;
  long n = 0, extreme_hi = 0, extreme_lo = 0;
  for (int i = 0; i < image.rows; i += 4) {
    const unsigned char* p = image.ptr<unsigned char>(i);
    for (int j = 0; j < image.cols; j += 4) {
      const double v = p[j];
      sum += v, sum2 += v * v, ++n;
      extreme_hi += p[j] == 255;
      extreme_lo += p[j] == 0;
    }
  }
  const double mean = sum / n, sd = std::sqrt(std::max(0.0, sum2 / n - mean * mean));
  char buf[200];
  // Saturation first: a saturated frame is also flat.
  if (extreme_hi > options.saturated_fraction * n) {
    std::snprintf(buf, sizeof buf, "saturated frame (%.0f %% of pixels at 255)", 100.0 * extreme_hi / n);
    *why = buf;
    return true;
  }
  if (sd < options.min_std) {
    std::snprintf(buf, sizeof buf, "blank frame (grey-level std %.2f < %.2f, mean %.1f)", sd, options.min_std,
                  mean);
    *why = buf;
    return true;
  }
  if (extreme_lo > options.saturated_fraction * n) {
    std::snprintf(buf, sizeof buf, "blank frame (%.0f %% of pixels at 0)", 100.0 * extreme_lo / n);
    *why = buf;
    return true;
  }
  return false;
}

}  // namespace semvs
