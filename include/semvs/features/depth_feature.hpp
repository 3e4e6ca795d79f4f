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

#include <algorithm>
#include <cmath>

namespace semvs {

struct DepthFeatureOptions {
  int level = 1;               // precise estimate: sharpness on the frame binned 2^level
  int far_level = 2;           // far estimate: binned 2^far_level ...
  double far_smoothing = 1.0;  // ... and smoothed (pixels of that level)
  double far_switch = 16e-6;   // metres: the far estimate takes over beyond this depth error ...
  // ... when this many successive pairs of update() say so on the same side. One pair's far estimate can
  // spike past far_switch near the goal (its slope is each pair's own, noisy where the beam's alpha is small:
  // at 1500x and 7 mm, +16 and +18 um readings at 0.2 and 0.4 um from the goal each moved the stage 2 um);
  // the precise estimate, saturated but of the right sign far out, drives the pair in between.
  int far_confirm = 2;
  // The far estimate takes over only beyond far_switch_k times its own pair std at the goal as well
  // (setFarErrorStd), where that is above far_switch. Where the beam's alpha is small against the far
  // level's pixel (500x: DOF 67 um, 0.9 um pixels at level 2) one far pair scatters by about as much as
  // far_switch itself at the goal: its spikes past far_switch were confirmed about once in ten pairs, each
  // moved the stage by up to 3 um and put 0.8 um into the running mean of the convergence test.
  double far_switch_k = 4;
  // Weight of the newest error in the running mean. 0: set from the measured noise of e, so that the
  // running mean's std is filter_target_std (the weight kept in [min_filter, 1]): a noisier sample is
  // averaged over more pairs.
  double filter = 0;
  double filter_target_std = 0.15e-6;  // metres
  double min_filter = 0.04;
  // Where min_filter would hold the running mean's steady std (errorStd sqrt(weight)) above this, the
  // weight's floor is lowered to what brings it there, down to least_filter (max_steady_std 0: min_filter
  // always). A noisier sample is averaged over more pairs instead of converging on a mean as noisy as the
  // tolerance; with a floor so lowered the first 1 / weight pairs are averaged equally (update()).
  double max_steady_std = 0;
  double least_filter = 0.005;
  // Weight of the newest squared change of e in the running noise estimate (after the first 1/noise_rate
  // changes, which are averaged equally).
  double noise_rate = 0.1;
  void validate() const;  // throws semvs::Error naming the bad field
};

class DepthFeature {
 public:
  DepthFeature() = default;
  // The desired pair: the averaged references (for the slope dG/dvar, low-noise) and the means of their
  // single frames' measures (for f^*: the noise's share of G is then the same as in the loop's frames).
  DepthFeature(const cv::Mat& desired_plus, const cv::Mat& desired_minus, const WobbleSample& plus,
               const WobbleSample& minus, double wobble, const BeamModel& beam,
               const DepthFeatureOptions& options);

  void reset();  // forget the previous frame, the running mean and the measured noise (a new run)
  // The std of e expected before any pair of the run is measured (from the desired frames' scatter:
  // predictedPairStd); 0: unknown (the filter weight is then 1 until a change is measured).
  void setPriorErrorStd(double metres) { prior_error_std_ = metres; }
  // The std of one pair's far estimate at the goal (predictedFarPairStd of the desired frames' scatter of
  // G_far); 0: unknown (the switch is far_switch alone).
  void setFarErrorStd(double metres) { far_error_std_ = metres; }
  // The depth error beyond which the far estimate takes over: far_switch, or far_switch_k times the far
  // estimate's pair std where that is larger.
  double farSwitch() const { return std::max(options_.far_switch, options_.far_switch_k * far_error_std_); }
  // The std of the far estimate of one pair at the goal from the frame-to-frame std of G_far at each side:
  // near the goal G_far+ - G_far- is close to 0, so the noise of each pair's own slope hardly enters.
  double predictedFarPairStd(double G_far_std_plus, double G_far_std_minus) const;
  // The precise estimate from the measured response R = d(G+ - G-)/dW of the desired pose (per metre),
  // f^ = (G+ - G-) / R, instead of the model's slope (dG/dvar of the averaged desired frames times the
  // wobble's variance step, which their noise inflates on a faint texture). f^* is recomputed with it.
  void setMeasuredResponse(double response);
  double response() const;  // the slope in use: measured, or the model's
  // Measures a frame scanned at parity +1 (W + wobble) or -1; with the previous frame of the other parity
  // it updates the error. Returns true if this frame completed a pair with a finite estimate.
  bool update(const cv::Mat& frame, int parity);
  // Carries the running mean along with a known change of the depth error since the last pair (the
  // stage's measured motion: +d for a displacement d of the camera towards the sample), so that it averages
  // the pairs as if all were measured at the current pose. Without it the mean holds the pairs of the
  // approach: at 500x, where one pair scatters by 1 um and the mean's weight stays at min_filter, it read
  // within its band while the stage was still 1 to 3.7 um off and the newest pairs said so.
  void shiftFiltered(double de) {
    if (have_filtered_) filtered_ += de;
  }
  // One frame's sharpness measures, apart from the running state (the registration's look-and-move pairs
  // its two frames itself with pairError()).
  WobbleSample measure(const cv::Mat& frame) { return meter_.measure(frame); }
  // e = f^ - f^* of a pair; *focus_error gets the precise f^ (NaN if the pair has no texture). The far
  // estimate when it says beyond farSwitch() (one pair: no far_confirm).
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
  // The std of one e, measured frame to frame. Successive pairs share a frame (e_k = n_k - n_(k-1) and
  // e_(k+1) = n_(k+1) - n_(k-1)... up to the sign of the side), so the change of e between two pairs has the
  // variance of one e: the running RMS of the change is the std of e (while the sample stands still). The
  // prior (setPriorErrorStd) before the first change.
  double errorStd() const;
  // The std of the running mean filteredError() from errorStd(): the mean's weights w_i on the pairs, whose
  // neighbours are correlated by 1/2 (the shared frame), give var = s^2 (sum w_i^2 + sum w_i w_(i+1)).
  double filteredStd() const;
  double filterWeight() const;  // the weight the next pair gets in the running mean
  // The std the running mean settles to at that weight a (weights a (1 - a)^i, neighbours correlated by
  // 1/2): errorStd() sqrt(a).
  double steadyFilteredStd() const { return errorStd() * std::sqrt(filterWeight()); }

  // The std of f^ of one pair predicted from the per-frame scatter of G on each side (std_plus, std_minus
  // of G over single frames at W + wobble and W - wobble): f^ is linear in G+ - G-.
  double predictedPairStd(double G_std_plus, double G_std_minus) const;
  // Prefer priorErrorStd over the running one (the sample's motion enters the frame-to-frame change): set
  // when the prior comes from the desired frames, measured standing still at the goal.
  void preferPrior(bool prefer) { prefer_prior_ = prefer; }

 private:
  DepthFeatureOptions options_;
  BeamModel fine_, far_;  // the beam model at the two binned pixel sizes
  double wobble_ = 0;
  double desired_focus_error_ = 0, desired_far_focus_error_ = 0, desired_dG_dvariance_ = 0;
  double desired_far_dG_dvariance_ = 0;
  WobbleMeter meter_;
  // The precise and far estimates of e of a pair (NaN where the pair has no texture).
  void pairErrors(const WobbleSample& plus, const WobbleSample& minus, double* focus_error, double* e_fine,
                  double* e_far) const;
  double confirmedPairError(const WobbleSample& plus, const WobbleSample& minus, double* focus_error);

  WobbleSample last_sample_;
  int last_parity_ = 0;
  int far_run_ = 0;  // successive pairs whose far estimate is beyond farSwitch(), signed by its side
  bool have_error_ = false, have_filtered_ = false;
  int filtered_pairs_ = 0;  // pairs in the running mean
  double error_ = 0, filtered_ = 0, focus_error_ = 0;
  double change_square_ = 0;  // running mean of (e - e_previous)^2 (with options_.filter: equations())
  int changes_ = 0;
  double noise_square_ = 0;  // running mean of (e - e_previous)^2 for errorStd()
  int noise_changes_ = 0;
  double prior_error_std_ = 0;
  double far_error_std_ = 0;
  bool prefer_prior_ = false;
  double measured_response_ = 0;  // 0: the model's slope
  double desired_G_plus_ = 0, desired_G_minus_ = 0;
  double w_square_ = 0, w_adjacent_ = 0, w_last_ = 0;  // the running mean's weights: sum w^2, sum w_i w_i+1
};

}  // namespace semvs
