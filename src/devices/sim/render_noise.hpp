#pragma once
// Scan noise for the simulated SEM: additive Gaussian noise whose std may grow with the signal (a
// Poisson-like share at short dwell times), then rounding to 8 bits. Gaussian samples come from
// xoshiro256+ and a 4096-entry inverse-CDF table scaled to unit variance (five 12-bit draws per 64-bit
// word): about 1 ns a sample, against ~20 ns for cv::randn, deterministic for a seed on every platform.

#include <visp3/core/vpImage.h>

#include <opencv2/core/mat.hpp>

#include <array>
#include <cstdint>
#include <vector>

namespace semvs {

class ScanNoise {
 public:
  explicit ScanNoise(uint64_t seed);

  // out(u, v) = clamp(round(clean + n), 0, 255), n ~ N(0, s(clean)^2) with
  //   s(g) = sqrt(std^2 - 1/12) ((1 - f) + f g / 127.5),
  // so that after 8-bit rounding (variance 1/12) the total at mid grey is std. clean: CV_32F, grey 0..255.
  void apply(const cv::Mat& clean, double std, double signal_fraction, vpImage<unsigned char>* out);

  // One standard normal sample from the same stream (for tests of the table).
  double gaussian();
  uint64_t next();  // xoshiro256+

 private:
  std::array<uint64_t, 4> s_{};
  std::vector<float> table_;  // inverse normal CDF at (i + 0.5) / 4096, unit variance
  std::vector<float> n_;      // one row of standard normal samples
};

}  // namespace semvs
