#pragma once
// A flat-shaded rendering of a CAD model in one tracking camera, with known ground truth, for tests,
// benchmarks and the synthetic checks of docs/model-tracking.md: the faces that face the camera are filled
// back to front (painter's order, exact for convex parts and for faces that do not interleave in depth), at
// `supersampling` times the resolution and averaged down, so edges are anti-aliased; then an optional
// Gaussian blur and Gaussian noise.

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

}  // namespace semvs
