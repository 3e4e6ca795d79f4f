#pragma once
// The simulated SEM's scan noise on any noise-free frame (renderings other than the planar sample's, such as
// the CAD parts of tracking/model_render.hpp): the same generator and the same std as SimulatedSem::acquire,
// Table 1 of Kudryavtsev et al. for the scan speed, with its signal-dependent share, then 8-bit rounding.

#include <opencv2/core/mat.hpp>

#include <cstdint>
#include <memory>

namespace semvs {

class SemScanNoise {
 public:
  // scan_speed 1..8 (throws semvs::Error outside); noise_scale multiplies the std (SemSettings::noise_scale).
  SemScanNoise(int scan_speed, std::uint64_t seed, double noise_scale = 1.0);
  ~SemScanNoise();
  SemScanNoise(SemScanNoise&&) noexcept;
  SemScanNoise& operator=(SemScanNoise&&) noexcept;

  // The 8-bit frame of a CV_32F one (grey 0..255); successive calls draw new noise.
  cv::Mat apply(const cv::Mat& clean_f32);
  double noiseStd() const { return std_; }  // grey levels at mid grey, rounding included

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  double std_ = 0, signal_fraction_ = 0;
};

}  // namespace semvs
