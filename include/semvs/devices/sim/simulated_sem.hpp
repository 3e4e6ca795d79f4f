#pragma once
// A simulated SEM: renders the textured planar sample carried by the stage under parallel (or, at low
// magnification, perspective) projection, with per-pixel Gaussian defocus from each point's own distance to
// the focus plane (beam diameter d(dz) = sqrt(d0^2 + (2 alpha dz)^2), alpha = A / (2 WD)), scan-speed noise
// and frame time from Table 1 of Kudryavtsev et al. (docs/references.md), brightness/contrast that vary with
// working distance, slow drift, and a sample that keeps moving during the scan (its pose is sampled per band
// of scan lines). Deterministic for a given seed. No algorithm depends on this class: it is just another
// Microscope. Threads: every method may be called from any thread (one mutex; a query waits while acquire()
// renders), except settings(), whose reference only the thread that changes the settings may read.

#include "semvs/camera/camera_model.hpp"
#include "semvs/core/clock.hpp"
#include "semvs/devices/microscope.hpp"
#include "semvs/devices/sim/sample_texture.hpp"
#include "semvs/io/scene.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <functional>
#include <memory>

namespace semvs {

// Pose of the sample frame s in the SEM frame c at clock time t: cMs(t).
using SamplePoseProvider = std::function<vpHomogeneousMatrix(double t)>;

enum class SemFault {
  kNone,
  kFrameTimeout,    // the next `count` acquire() calls answer kTimeout (after the frame timeout elapses)
  kSetRefused,      // the next `count` set*() calls answer kCommunicationFailed and change nothing
  kBlankFrame,      // the next `count` frames are uniformly dark (beam blanked)
  kSaturatedFrame,  // the next `count` frames are uniformly white (detector saturated)
};

// Table 1 of Kudryavtsev et al. (Zeiss Auriga 60, 1024x768, 8-bit), interpolated between the listed speeds:
// cycle time log-linearly, noise std linearly. Throw semvs::Error outside 1..8.
double scanCycleTime(int scan_speed);  // seconds, for 1024 x 768 pixels
double scanNoiseStd(int scan_speed);   // grey levels (of 255)
// Share of the noise std that grows with the signal (Poisson-like, short dwell times): the std at grey g is
// Table 1's times (1 - f) + f g / 127.5, f = 0.4 at speed 1 down to 0 at speed 5 and slower. A modelling
// choice: the paper gives only the total std.
double scanSignalNoiseFraction(int scan_speed);

class SimulatedSem : public Microscope {
 public:
  SimulatedSem(const SemSettings& settings, std::shared_ptr<const SampleTexture> texture,
               std::shared_ptr<Clock> clock, SamplePoseProvider cMs);

  // Scans one frame: the clock advances by frameTime() in scan_bands steps, the pose provider is asked for
  // cMs at the middle of each band of lines, then noise and 8-bit rounding. Faults per injectFault().
  Status acquire(Frame* frame) override;
  double workingDistance() const override;
  Status setWorkingDistance(double metres) override;
  double magnification() const override;
  Status setMagnification(double magnification) override;
  int scanSpeed() const override;
  Status setScanSpeed(int speed) override;
  // Table 1's cycle time for the scan speed, scaled by width x height / (1024 x 768) (same dwell time).
  double frameTime() const override;
  double pixelSizeX() const override;
  double pixelSizeY() const override;
  unsigned width() const override;
  unsigned height() const override;
  const MicroscopeLimits& limits() const override;

  // Renders what the SEM would show for a fixed sample pose cMs at the current settings (defocus,
  // brightness and contrast included), without noise, drift or clock time: desired images and tests.
  // Grey levels 0..255 as float (CV_32F).
  void renderNoiseFree(const vpHomogeneousMatrix& cMs, cv::Mat* image_f32) const;

  // Ground truth: cZ of the sample point on the optical axis at time t (the distance the SEM must focus at),
  // and the focus error W - cZ at time t (calls the pose provider, drift included).
  double sampleFocusDistance(double t) const;
  double focusError(double t) const;
  // The pose the renderer images at time t: the provider's cMs(t) with the slow drift applied (a
  // translation in the image plane). Ground truth for an image's pixels; equal to cMs(t) if drift_speed = 0.
  vpHomogeneousMatrix imagedSamplePose(double t) const;
  // That drift alone at time t: the translation (SEM frame, metres) imagedSamplePose adds to cMs(t).
  vpTranslationVector imageDrift(double t) const;
  double depthOfField() const;          // 2 delta WD / (A M) at the current settings
  const SemSettings& settings() const;  // current values (working distance, magnification, scan speed)

  void injectFault(SemFault fault, int count = 1);

  // The projection the renderer uses, for ground truth: pixel centres at integer coordinates, so
  // u0 = (width - 1) / 2, v0 = (height - 1) / 2. Perspective: centre of projection on the axis at
  // cZ = W0 - perspective_distance (W0 the working distance at construction, fixed when focus changes),
  // px_perspective = px * perspective_distance.
  double u0() const;
  double v0() const;
  double projectionCentreZ() const;
  // That projection as the library's camera model, at the current magnification: the very model the
  // renderer images through (no distortion). Parallel: its frame is the SEM frame c, px, py in pixels per
  // metre. Perspective: its frame is c moved along the axis to the projection centre (a point cX is at
  // cX - (0, 0, projectionCentreZ()) in it), px, py in pixels: the scene's pixels per metre times
  // W0 - projectionCentreZ(), so that they hold on the plane cZ = W0.
  CameraModel camera() const;
  // camera() for a parallel scene: the truth a program gives the servo or a tracker in place of a
  // calibration. Throws semvs::Error for a perspective scene (its camera frame is not the SEM frame).
  CameraModel parallelCamera() const;

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

}  // namespace semvs
