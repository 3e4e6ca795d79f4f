#pragma once
// The photometric feature of the hybrid servo, coarse to fine: for each rung of the image pyramid the two
// desired references (frames at W + wobble and W - wobble), and the buffers of the current frame's pyramid.
// compute() turns a frame into the normal equations of its photometric error (FeatureEquations) without
// allocating once each rung has been used once.

#include "semvs/features/photometric.hpp"

#include <opencv2/core/mat.hpp>

#include <cstdint>
#include <vector>

namespace semvs {

// cv::pyrDown(image, *out) (the 5-tap binomial blur with BORDER_REFLECT_101, the even rows and columns kept,
// the size halved rounding up) into a row buffer that persists between calls: cv::pyrDown allocates its
// buffers on every call, even into a preallocated *out. CV_8U gives what cv::pyrDown gives (integer sums,
// rounded as OpenCV rounds them), CV_32F the same within float rounding.
// Allocates only for an image larger than every one before (or when *out changes size).
class PyramidDownsampler {
 public:
  // image: CV_8U or CV_32F, one channel; *out gets its type. *out may be image.
  void apply(const cv::Mat& image, cv::Mat* out);

 private:
  std::vector<int> rows_u8_;                // the row pass of a CV_8U image: image rows x out cols
  std::vector<float> rows_f32_;             // the same for CV_32F
  std::vector<std::uint16_t> parity_sums_;  // CV_8U with AVX2: one row's five-row sums, even and odd columns
};

// One rung: the image pyramid level (PyramidDownsampler, i.e. cv::pyrDown, this many times), the extra
// smoothing there (pixels of the level) and the gradient the interaction uses.
struct PhotometricLevel {
  int level = 0;
  double smoothing_sigma = 0;
  GradientSource gradient = GradientSource::kDesired;
};

class PhotometricPyramidFeature {
 public:
  PhotometricPyramidFeature() = default;
  // desired_plus/minus: CV_32F level-0 references; camera: the level-0 camera, parallel, of the
  // references' size; plane: the desired sample plane. Allocates the references of every rung.
  PhotometricPyramidFeature(const cv::Mat& desired_plus, const cv::Mat& desired_minus,
                            const CameraModel& camera, const DepthPlane& plane,
                            const std::vector<PhotometricLevel>& levels);

  // The normal equations of e = I - I* on `rung` for a CV_8U level-0 frame scanned at parity +1 (W +
  // wobble) or -1; *out gets J^T J, J^T e, e^T e, the pixel count, and as noise the RMS of e (grey levels:
  // at the goal, what is left of e is the scan noise of the two images).
  void compute(const cv::Mat& frame, int parity, int rung, FeatureEquations* out);

  // Depth of the sample plane on the optical axis (x = y = 0), metres: where the law puts the point the
  // rotations turn about.
  double axisDepth(int rung, int parity) const;
  int rungs() const { return static_cast<int>(rungs_.size()); }
  bool empty() const { return rungs_.empty(); }

 private:
  struct Rung {
    PhotometricLevel level;
    PhotometricReference plus, minus;
  };
  const PhotometricReference& reference(int rung, int parity) const;
  void buildPyramid(const cv::Mat& frame, int levels);

  std::vector<Rung> rungs_;
  std::vector<cv::Mat> pyramid_;  // kept between frames: each level's buffer is reused
  PyramidDownsampler downsampler_;
};

}  // namespace semvs
