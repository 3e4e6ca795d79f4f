#pragma once
// A flat-shaded rendering of a CAD model in one tracking camera, with known ground truth, for tests,
// benchmarks and the synthetic checks of docs/model-tracking.md: the faces that face the camera are filled
// back to front (painter's order, exact for convex parts and for faces that do not interleave in depth), at
// `supersampling` times the resolution and averaged down, so edges are anti-aliased; then an optional
// Gaussian blur and Gaussian noise.
//
// renderModelSem is the SEM's view of the same part, noise-free (the simulated SEM's scan noise is added by
// devices/sim/scan_noise.hpp, so there is one noise model): secondary-electron contrast, i.e. a face's yield
// rises with the beam's incidence angle theta (the secant law, yield ~ 1 / cos theta) and electrons escaping
// near an edge brighten a band along it, then defocus that follows each pixel's own depth under the beam
// model of features/defocus.hpp.

#include "semvs/features/defocus.hpp"
#include "semvs/tracking/cao_model.hpp"
#include "semvs/tracking/model_tracker.hpp"

#include <opencv2/core/mat.hpp>

#include <cstdint>

namespace semvs {

struct ModelRenderOptions {
  int width = 640, height = 480;  // pixels
  int supersampling = 4;          // sub-pixels per pixel along each axis, 1 .. 8
  double background = 40;         // grey level of the background
  double face_dark = 90;          // grey level of a face seen edge-on ...
  double face_bright = 220;       // ... and of a face seen head-on (Lambertian in between)
  double blur_sigma_px = 0.7;     // 0: none
  double noise_sigma = 0;         // grey levels, additive Gaussian
  std::uint64_t seed = 1;         // of the noise
  // Throws semvs::Error naming the first option out of range.
  void validate() const;
};

// The 8-bit grey image camera `camera` sees of `model` at pose wMo.
cv::Mat renderModel(const CaoModel& model, const TrackingCamera& camera, const vpHomogeneousMatrix& wMo,
                    const ModelRenderOptions& options);

struct SemRenderOptions {
  int width = 640, height = 480;  // pixels
  int supersampling = 4;          // sub-pixels per pixel along each axis, 1 .. 8
  double background = 35;         // grey level of the substrate behind the part
  double face_grey = 70;          // grey level of a face under normal incidence (theta = 0)
  double max_tilt_gain = 3;       // the secant law's 1 / cos theta is capped at this (grazing faces)
  double edge_brightening = 60;   // grey levels added right at an edge of a face ...
  double edge_width_px = 1.5;     // ... decaying as exp(-distance / this) into the face
  // The beam (alpha, probe_size; its pixel_size is not used: the camera gives the pixel size at each
  // depth) and the focus plane's depth cZ in the camera frame, metres. A pixel's PSF sigma is
  // beam.diameter(focus_depth - cZ) / 2.3548 / pixel size.
  BeamModel beam;
  double focus_depth_m = 0.01;
  // Throws semvs::Error naming the first option out of range.
  void validate() const;
};

// The noise-free SEM image (CV_32F, grey levels 0..255) camera `camera` sees of `model` at pose wMo. The
// substrate lies at the depth of the part's farthest point.
cv::Mat renderModelSem(const CaoModel& model, const TrackingCamera& camera, const vpHomogeneousMatrix& wMo,
                       const SemRenderOptions& options);

}  // namespace semvs
