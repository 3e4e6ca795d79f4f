#pragma once
// A small stand-in Microscope for the autofocus unit tests, independent of the project's simulator: a fixed
// random texture blurred by a Gaussian whose sigma follows the beam model of docs/physics.md (beam diameter
// sqrt(d0^2 + (2 alpha dz)^2), alpha = A / (2 WD), d0 half a pixel, the diameter taken as the
// Gaussian's FWHM), plus Table 1's
// noise at the scan speed, on a SimulatedClock. The sample's focus distance is a function of time; faults
// (frame timeout, refused setting) are injected by count.

#include "semvs/core/clock.hpp"
#include "semvs/devices/microscope.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <functional>
#include <memory>

namespace semvs::test {

class FakeSem : public Microscope {
 public:
  struct Options {
    unsigned width = 512, height = 384;
    double magnification = 1000;
    double px_per_m_per_mag = 8970;
    double aperture = 30e-6, screen_pixel = 1e-4;
    double working_distance = 5e-3;  // initial setting
    double noise_std = 34.67;        // grey levels (Table 1, scan speed 2)
    double frame_time = 0.220;       // seconds (Table 1, scan speed 2)
    uint64_t seed = 7;
    double dof() const { return 2 * screen_pixel * working_distance / (aperture * magnification); }
  };

  explicit FakeSem(const Options& o, std::function<double(double)> focus = nullptr)
      : o_(o), wd_(o.working_distance), focus_(std::move(focus)), rng_(o.seed) {
    if (!focus_) focus_ = [wd = o.working_distance](double) { return wd; };
    // Texture with detail at every scale from about a pixel (band-limited like the simulator's textures,
    // which are averaged over the pixel footprint) to tens of pixels, mean 128, std about 40.
    cv::Mat acc(static_cast<int>(o.height), static_cast<int>(o.width), CV_32F, cv::Scalar(0));
    for (double s : {0.6, 1.5, 4.0, 10.0}) {
      cv::Mat n(acc.size(), CV_32F);
      rng_.fill(n, cv::RNG::NORMAL, 0, 1);
      cv::GaussianBlur(n, n, cv::Size(0, 0), s);
      cv::Scalar m, sd;
      cv::meanStdDev(n, m, sd);
      acc += n / sd[0];
    }
    cv::Scalar m, sd;
    cv::meanStdDev(acc, m, sd);
    texture_ = (acc - m[0]) * (40.0 / sd[0]) + 128.0;
  }

  std::shared_ptr<SimulatedClock> clock = std::make_shared<SimulatedClock>();
  int timeouts_after = -1;  // frames that succeed before acquire() times out (-1: never)
  int refuse_after = -1;    // sets that succeed before one is refused (-1: never)
  int frames = 0, sets = 0;

  double pixelSize() const { return 1.0 / (o_.px_per_m_per_mag * o_.magnification); }
  double focusAt(double t) const { return focus_(t); }
  double sigmaPixels(double dz) const {
    const double alpha = o_.aperture / (2 * wd_);
    const double d0 = 0.5 * pixelSize();
    return std::sqrt(d0 * d0 + 4 * alpha * alpha * dz * dz) / pixelSize() / 2.3548200450309493;
  }

  Status acquire(Frame* frame) override {
    if (timeouts_after >= 0 && frames >= timeouts_after) {
      clock->advance(limits_.frame_timeout);
      return Status(StatusCode::kTimeout, "no frame within the timeout");
    }
    const double t0 = clock->now();
    const double dz = wd_ - focus_(t0 + 0.5 * o_.frame_time);
    clock->advance(o_.frame_time);
    cv::Mat img;
    const double sigma = sigmaPixels(dz);
    cv::GaussianBlur(texture_, img, cv::Size(0, 0), sigma);
    cv::Mat noise(img.size(), CV_32F);
    rng_.fill(noise, cv::RNG::NORMAL, 0, o_.noise_std);
    img += noise;
    frame->image.resize(o_.height, o_.width);
    cv::Mat out(static_cast<int>(o_.height), static_cast<int>(o_.width), CV_8U, frame->image.bitmap);
    img.convertTo(out, CV_8U);  // saturates to 0..255
    frame->timestamp = clock->now();
    frame->scan_start = t0;
    frame->index = static_cast<uint64_t>(frames);
    frame->working_distance = wd_;
    frame->magnification = o_.magnification;
    frame->scan_speed = 2;
    frame->pixel_size = pixelSize();
    ++frames;
    return Status::ok();
  }
  double workingDistance() const override { return wd_; }
  Status setWorkingDistance(double m) override {
    if (refuse_after >= 0 && sets >= refuse_after)
      return Status(StatusCode::kCommunicationFailed, "set refused");
    const Status s = checkWorkingDistance(limits_, m);
    if (!s) return s;
    ++sets;
    wd_ = m;
    return Status::ok();
  }
  double magnification() const override { return o_.magnification; }
  Status setMagnification(double) override { return Status(StatusCode::kNotSupported, "fixed"); }
  int scanSpeed() const override { return 2; }
  Status setScanSpeed(int) override { return Status(StatusCode::kNotSupported, "fixed"); }
  double frameTime() const override { return o_.frame_time; }
  double pixelSizeX() const override { return pixelSize(); }
  double pixelSizeY() const override { return pixelSize(); }
  unsigned width() const override { return o_.width; }
  unsigned height() const override { return o_.height; }
  const MicroscopeLimits& limits() const override { return limits_; }

  MicroscopeLimits limits_;

 private:
  Options o_;
  double wd_;
  std::function<double(double)> focus_;
  cv::RNG rng_;
  cv::Mat texture_;
};

}  // namespace semvs::test
