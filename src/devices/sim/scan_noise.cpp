#include "semvs/devices/sim/scan_noise.hpp"

#include "render_noise.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sim/simulated_sem.hpp"

#include <cmath>

namespace semvs {

struct SemScanNoise::Impl {
  explicit Impl(std::uint64_t seed) : noise(seed) {}
  ScanNoise noise;
  vpImage<unsigned char> frame;
};

SemScanNoise::SemScanNoise(int scan_speed, std::uint64_t seed, double noise_scale)
    : impl_(std::make_unique<Impl>(seed)),
      std_(scanNoiseStd(scan_speed) * noise_scale),
      signal_fraction_(scanSignalNoiseFraction(scan_speed)) {
  if (!(std::isfinite(noise_scale) && noise_scale >= 0))
    throw Error("SemScanNoise: noise_scale: expected a finite factor >= 0");
}

SemScanNoise::~SemScanNoise() = default;
SemScanNoise::SemScanNoise(SemScanNoise&&) noexcept = default;
SemScanNoise& SemScanNoise::operator=(SemScanNoise&&) noexcept = default;

cv::Mat SemScanNoise::apply(const cv::Mat& clean_f32) {
  if (clean_f32.type() != CV_32FC1 || clean_f32.empty())
    throw Error("SemScanNoise: expected a non-empty CV_32F frame");
  impl_->noise.apply(clean_f32, std_, signal_fraction_, &impl_->frame);
  return cv::Mat(clean_f32.rows, clean_f32.cols, CV_8UC1, impl_->frame.bitmap).clone();
}

}  // namespace semvs
