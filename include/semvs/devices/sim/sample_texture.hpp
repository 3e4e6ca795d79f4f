#pragma once
// What the simulated SEM sees on the sample plane: a grey-level function of the sample coordinates
// (sX, sY) in metres, given as a raster texture with its pixel size, or as an analytic calibration
// pattern rendered with supersampling (so that corner positions do not lean on a detector's bias).

#include "semvs/devices/sim/render_pyramid.hpp"
#include "semvs/io/pattern_spec.hpp"

#include <opencv2/core/mat.hpp>

#include <memory>
#include <string>

namespace semvs {

class SampleTexture {
 public:
  virtual ~SampleTexture() = default;
  // Grey level in [0, 1] at sample coordinates (metres), averaged over a square footprint of side
  // `footprint` metres (0: the value at the point). The reference in tests; the renderer uses pyramid().
  virtual double sample(double sx, double sy, double footprint) const = 0;
  // Extent of the textured area (metres, centred on the origin); outside it the grey level is background().
  virtual double width() const = 0;
  virtual double height() const = 0;
  virtual double background() const = 0;
  // Pre-filtered raster levels for the fast renderer, or null (the simulator then rasterizes sample()).
  virtual const TexturePyramid* pyramid() const { return nullptr; }
};

// A grayscale image laid on the sample, centred, texture pixel (i, j) at sX = (i + 0.5 - W/2) p,
// sY = -(j + 0.5 - H/2) p (docs/frames.md). The background is the image's mean grey. 8- or 16-bit images
// (16-bit scaled by 1/65535), colour images converted to grey. Throws semvs::Error naming the file if it
// cannot be read or is not an image, and naming the argument if pixel_size is not positive and finite.
std::shared_ptr<SampleTexture> loadRasterTexture(const std::string& path, double pixel_size);
// grey: CV_8UC1 (0..255) or CV_32FC1 (0..1).
std::shared_ptr<SampleTexture> makeRasterTexture(const cv::Mat& grey, double pixel_size);

// The analytic pattern as a SampleTexture: a chessboard of (cols + 1) x (rows + 1) squares, the top-left
// one black, with a white margin one square wide; or black discs of diameter spacing / 2 on white with a
// margin of one spacing. Background (outside the margin) white. Its raster for the renderer has exact
// area coverage per texel (at most 4096 texels a side).
std::shared_ptr<SampleTexture> makePatternTexture(const PatternSpec& spec);

}  // namespace semvs
