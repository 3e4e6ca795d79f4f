#pragma once
// The depth-from-sharpness feature of the hybrid servo (docs/servo.md): frames alternate between working
// distances W + wobble and W - wobble, and each frame with the one before (the other side) gives the signed
// focus error f^ (focusErrorFromWobble). Its error is e = f^ - f^*, f^* measured the same way on the desired
// pair; since f = W - cZ, a camera displacement d_z towards the sample changes e by +d_z: J = [0 0 1 0 0 0].
// Near the goal the precise estimate (fine level, the desired pair's slope); far from it, where that one
// saturates, the far estimate (coarser, smoothed, each pair's own slope), which stays monotonic.

#include "semvs/features/defocus.hpp"
#include "semvs/features/photometric.hpp"

#include <opencv2/core/mat.hpp>

namespace semvs {

struct DepthFeatureOptions {
  int level = 1;               // precise estimate: sharpness on the frame binned 2^level
  int far_level = 2;           // far estimate: binned 2^far_level ...
  double far_smoothing = 1.0;  // ... and smoothed (pixels of that level)
  double far_switch = 16e-6;   // metres: the far estimate takes over beyond this depth error
  double filter = 0.3;         // weight of the newest error in the running mean
  void validate() const;       // throws semvs::Error naming the bad field
};

class DepthFeature {
 public:
  DepthFeature() = default;
  // The desired pair: the averaged references (for the slope dG/dvar, low-noise) and the means of their
  // single frames' measures (for f^*: the noise's share of G is then the same as in the loop's frames).
  DepthFeature(const cv::Mat& desired_plus, const cv::Mat& desired_minus, const WobbleSample& plus,
               const WobbleSample& minus, double wobble, const BeamModel& beam,
               const DepthFeatureOptions& options);

  void reset();  // forget the previous frame and the running mean (a new run)
  // Measures a frame scanned at parity +1 (W + wobble) or -1; with the previous frame of the other parity
  // it updates the error. Returns true if this frame completed a pair with a finite estimate.
  bool update(const cv::Mat& frame, int parity);
  // One frame's sharpness measures, apart from the running state (the registration's look-and-move pairs
  // its two frames itself with pairError()).
  WobbleSample measure(const cv::Mat& frame) { return meter_.measure(frame); }
  // e = f^ - f^* of a pair; *focus_error gets the precise f^ (NaN if the pair has no texture).
  double pairError(const WobbleSample& plus, const WobbleSample& minus, double* focus_error) const;

  // The normal equations of e (one sample: J^T J = e_z e_z^T, J^T e = e_z e, e^T e) and as noise the running
  // RMS of the change of e between pairs over sqrt(2) (for independent pairs: the std of one e). Zero
  // equations before the first pair.
  void equations(FeatureEquations* out) const;

  bool valid() const { return have_error_; }             // a pair has been measured
  double error() const { return error_; }                // metres, the newest e
  double filteredError() const { return filtered_; }     // metres, its running mean
  bool filteredValid() const { return have_filtered_; }  // (set with the first pair)
  double focusError() const { return focus_error_; }     // f^ of the newest pair
  double desiredFocusError() const { return desired_focus_error_; }

 private:
  DepthFeatureOptions options_;
  BeamModel fine_, far_;  // the beam model at the two binned pixel sizes
  double wobble_ = 0;
  double desired_focus_error_ = 0, desired_far_focus_error_ = 0, desired_dG_dvariance_ = 0;
  WobbleMeter meter_;
  WobbleSample last_sample_;
  int last_parity_ = 0;
  bool have_error_ = false, have_filtered_ = false;
  double error_ = 0, filtered_ = 0, focus_error_ = 0;
  double change_square_ = 0;  // running mean of (e - e_previous)^2
  int changes_ = 0;
};

}  // namespace semvs
