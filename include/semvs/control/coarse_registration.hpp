#pragma once
// Coarse registration for starts far outside the photometric law's convergence domain (up to ~270 px and
// 10 deg at 1000x): the in-plane rigid motion (rotation about the principal point, then translation) that
// maps the current image onto the desired one, by FFT cross-correlation of band-passed images over a search
// of rotation angles on a reduced image (plain phase correlation, which whitens the spectrum, was tried
// first: on the blurred SEM texture its peak does not pick the right angle). The servo turns it into one
// look-and-move step of the stage before closing the loop.

#include <opencv2/core/mat.hpp>

namespace semvs {

struct CoarseRegistrationOptions {
  int level = 2;                // pyramid level the search runs on (each level halves the image)
  double max_angle_deg = 12;    // rotations searched in [-max, max]
  double angle_step_deg = 1.0;  // search step; the best angle is refined by a parabola
  void validate() const;        // throws semvs::Error naming the bad field
};

struct CoarseRegistration {
  // A point at pixel p of the current image is at c + R(angle) (p - c) + (du, dv) in the desired image,
  // c = (u0, v0) the principal point; pixels of level 0.
  double du = 0, dv = 0;
  double angle_rad = 0;
  double response = 0;  // normalized correlation peak (cosine similarity) of the best angle; low: no match
};

// current, desired: CV_8U or CV_32F single channel, same size. Allocates (it is not in the loop's hot path).
CoarseRegistration registerCoarse(const cv::Mat& current, const cv::Mat& desired, double u0, double v0,
                                  const CoarseRegistrationOptions& options = {});

// Level `level` of a Gaussian pyramid (cv::pyrDown `level` times) as 32-bit float: the coarse rungs of the
// registration and of the servo's coarse-to-fine schedule.
cv::Mat pyramidLevel(const cv::Mat& image, int level);

}  // namespace semvs
