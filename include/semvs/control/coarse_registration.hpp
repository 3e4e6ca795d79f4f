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
  // Half side (pixels of the level) of the square around the correlation peak left out of the sidelobe
  // statistics: the main lobe of the band-passed correlation is 2 .. 3 pixels wide.
  int sidelobe_exclusion = 4;
  void validate() const;  // throws semvs::Error naming the bad field
};

struct CoarseRegistration {
  // A point at pixel p of the current image is at c + R(angle) (p - c) + (du, dv) in the desired image,
  // c = (u0, v0) the principal point; pixels of level 0.
  double du = 0, dv = 0;
  double angle_rad = 0;
  double response = 0;  // normalized correlation peak (cosine similarity) of the best angle; low: no match
  // Confidence (docs/servo.md, "Registration confidence"), on the correlation surface of the best angle:
  // the peak-to-sidelobe ratio (peak minus the sidelobe mean, over the sidelobe std; the sidelobe is the
  // whole surface but the square of options.sidelobe_exclusion around the peak) and the ratio of the
  // highest sidelobe value to the peak (near 1: another shift matches as well, e.g. a periodic texture).
  double peak_to_sidelobe = 0;
  double second_peak_ratio = 1;
};

// The peak-to-sidelobe ratio and the second peak ratio of a correlation surface (CV_32F, circular: the
// exclusion square wraps around the borders) whose maximum is at `peak`.
void correlationPeakConfidence(const cv::Mat& surface, cv::Point peak, int exclusion,
                               double* peak_to_sidelobe, double* second_peak_ratio);

// current, desired: CV_8U or CV_32F single channel, same size. Allocates (it is not in the loop's hot path).
CoarseRegistration registerCoarse(const cv::Mat& current, const cv::Mat& desired, double u0, double v0,
                                  const CoarseRegistrationOptions& options = {});

// Level `level` of a Gaussian pyramid (cv::pyrDown `level` times) as 32-bit float: the coarse rungs of the
// registration and of the servo's coarse-to-fine schedule.
cv::Mat pyramidLevel(const cv::Mat& image, int level);

}  // namespace semvs
