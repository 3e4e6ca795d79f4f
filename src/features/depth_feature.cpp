#include "semvs/features/depth_feature.hpp"

#include "semvs/core/status.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace semvs {

void DepthFeatureOptions::validate() const {
  if (level < 0 || level > 4) throw Error("DepthFeatureOptions.level: must be in [0, 4]");
  if (far_level < level || far_level > 5) throw Error("DepthFeatureOptions.far_level: must be in [level, 5]");
  // gaussianSmooth's kernel holds at most 63 taps: sigma <= 10 px.
  if (!(far_smoothing > 0 && far_smoothing <= 10))
    throw Error("DepthFeatureOptions.far_smoothing: must be in (0, 10] pixels");
  if (!(far_switch > 0)) throw Error("DepthFeatureOptions.far_switch: must be positive");
  if (!(filter >= 0 && filter <= 1))
    throw Error("DepthFeatureOptions.filter: must be in [0, 1] (0: from the measured noise)");
  if (!(filter_target_std > 0)) throw Error("DepthFeatureOptions.filter_target_std: must be positive");
  if (!(min_filter > 0 && min_filter <= 1)) throw Error("DepthFeatureOptions.min_filter: must be in (0, 1]");
  if (!(max_steady_std >= 0)) throw Error("DepthFeatureOptions.max_steady_std: must be >= 0");
  if (!(least_filter > 0)) throw Error("DepthFeatureOptions.least_filter: must be positive");
  if (!(noise_rate > 0 && noise_rate <= 1)) throw Error("DepthFeatureOptions.noise_rate: must be in (0, 1]");
  if (!(far_switch_k >= 0)) throw Error("DepthFeatureOptions.far_switch_k: must be >= 0");
  if (far_confirm < 1 || far_confirm > 100)
    throw Error("DepthFeatureOptions.far_confirm: must be in [1, 100]");
}

DepthFeature::DepthFeature(const cv::Mat& desired_plus, const cv::Mat& desired_minus,
                           const WobbleSample& plus, const WobbleSample& minus, double wobble,
                           const BeamModel& beam, const DepthFeatureOptions& options)
    : options_(options),
      fine_(beam),
      far_(beam),
      wobble_(wobble),
      meter_(options.level, options.far_level, options.far_smoothing) {
  options_.validate();
  beam.validate();
  if (!(wobble > 0)) throw Error("DepthFeature: the wobble must be positive");
  if (!(plus.G > 0 && minus.G > 0))
    throw Error("DepthFeature: the desired view has no per-frame sharpness (use acquireDesired)");
  fine_.pixel_size = beam.pixel_size * std::ldexp(1.0, options_.level);
  far_.pixel_size = beam.pixel_size * std::ldexp(1.0, options_.far_level);
  // The desired pair: its slope dG/dvar (averaged, low-noise frames) serves the current pairs too; its focus
  // errors come from the per-frame means, as the current pairs' do.
  cv::Mat bp, bm;
  binImage(desired_plus, options_.level, &bp);
  binImage(desired_minus, options_.level, &bm);
  desired_dG_dvariance_ = 0.5 * (measureDefocus(bp).dG_dvariance + measureDefocus(bm).dG_dvariance);
  desired_focus_error_ = focusErrorFromWobble(plus.G, minus.G, desired_dG_dvariance_, fine_, wobble);
  desired_G_plus_ = plus.G, desired_G_minus_ = minus.G;
  desired_far_dG_dvariance_ = 0.5 * (plus.dG_dvariance_far + minus.dG_dvariance_far);
  desired_far_focus_error_ =
      focusErrorFromWobble(plus.G_far, minus.G_far, desired_far_dG_dvariance_, far_, wobble);
  if (!std::isfinite(desired_focus_error_) || !std::isfinite(desired_far_focus_error_))
    throw Error("DepthFeature: the desired images have no texture (no sharpness slope)");
}

void DepthFeature::reset() {
  last_parity_ = 0;
  far_run_ = 0;
  have_error_ = have_filtered_ = false;
  filtered_pairs_ = 0;
  change_square_ = 0;
  changes_ = 0;
  noise_square_ = 0;
  noise_changes_ = 0;
  w_square_ = w_adjacent_ = w_last_ = 0;
}

double DepthFeature::errorStd() const {
  if (prefer_prior_ && prior_error_std_ > 0) return prior_error_std_;
  return noise_changes_ > 0 ? std::sqrt(noise_square_) : prior_error_std_;
}

void DepthFeature::setMeasuredResponse(double response) {
  if (!(std::isfinite(response) && response < 0))
    throw Error(
        "DepthFeature::setMeasuredResponse: the response must be finite and negative (G peaks in focus)");
  measured_response_ = response;
  desired_focus_error_ = (desired_G_plus_ - desired_G_minus_) / response;
}

double DepthFeature::response() const {
  return measured_response_ != 0 ? measured_response_
                                 : desired_dG_dvariance_ * fine_.wobbleVarianceSlope(wobble_);
}

double DepthFeature::filterWeight() const {
  if (options_.filter > 0) return options_.filter;
  const double s = errorStd();
  if (!(s > 0)) return 1.0;
  const double r = options_.filter_target_std / s;
  double floor = options_.min_filter;
  if (options_.max_steady_std > 0) {
    const double q = options_.max_steady_std / s;
    floor = std::clamp(q * q, std::min(options_.least_filter, options_.min_filter), options_.min_filter);
  }
  return std::clamp(r * r, floor, 1.0);
}

double DepthFeature::filteredStd() const {
  if (!have_filtered_) return std::numeric_limits<double>::infinity();
  return errorStd() * std::sqrt(w_square_ + w_adjacent_);
}

double DepthFeature::predictedPairStd(double G_std_plus, double G_std_minus) const {
  return std::hypot(G_std_plus, G_std_minus) / std::abs(response());
}

double DepthFeature::predictedFarPairStd(double G_far_std_plus, double G_far_std_minus) const {
  return std::hypot(G_far_std_plus, G_far_std_minus) /
         std::abs(desired_far_dG_dvariance_ * far_.wobbleVarianceSlope(wobble_));
}

void DepthFeature::pairErrors(const WobbleSample& p, const WobbleSample& m, double* focus_error,
                              double* e_fine, double* e_far) const {
  // Near the goal: the precise estimate. It is linear in f only to first order: far out of focus the frames'
  // slope is much smaller than the desired pair's and it saturates (at f = -66 um it read -18 um), so that
  // f^ - f^* can even cross zero at a false depth. The far estimate takes over beyond farSwitch().
  const double f =
      measured_response_ != 0
          ? (p.G > 0 && m.G > 0 ? (p.G - m.G) / measured_response_ : std::numeric_limits<double>::quiet_NaN())
          : focusErrorFromWobble(p.G, m.G, desired_dG_dvariance_, fine_, wobble_);
  const double ff =
      focusErrorFromWobble(p.G_far, m.G_far, 0.5 * (p.dG_dvariance_far + m.dG_dvariance_far), far_, wobble_);
  *focus_error = f;
  *e_fine = f - desired_focus_error_;
  *e_far = ff - desired_far_focus_error_;
}

double DepthFeature::pairError(const WobbleSample& p, const WobbleSample& m, double* focus_error) const {
  double fine = 0, far = 0;
  pairErrors(p, m, focus_error, &fine, &far);
  if (!std::isfinite(fine)) return std::numeric_limits<double>::quiet_NaN();
  if (std::isfinite(far) && std::abs(far) > farSwitch()) return far;
  return fine;
}

// e of a pair for the loop: the far estimate once far_confirm successive pairs agree it is beyond
// farSwitch() on the same side (the run counted in far_run_).
double DepthFeature::confirmedPairError(const WobbleSample& p, const WobbleSample& m, double* focus_error) {
  double fine = 0, far = 0;
  pairErrors(p, m, focus_error, &fine, &far);
  if (!std::isfinite(fine)) return std::numeric_limits<double>::quiet_NaN();
  const bool beyond = std::isfinite(far) && std::abs(far) > farSwitch();
  const int side = far > 0 ? 1 : -1;
  far_run_ = !beyond ? 0 : (far_run_ * side > 0 ? far_run_ + side : side);
  return std::abs(far_run_) >= options_.far_confirm ? far : fine;
}

bool DepthFeature::update(const cv::Mat& frame, int parity) {
  const WobbleSample sample = meter_.measure(frame);
  bool paired = false;
  if (last_parity_ == -parity) {
    double f = 0;
    const double e = parity > 0 ? confirmedPairError(sample, last_sample_, &f)
                                : confirmedPairError(last_sample_, sample, &f);
    if (std::isfinite(e)) {
      // The weight is the one the noise measured so far sets, before this pair's change enters it: the
      // running mean's std (filteredStd) is then that of the weights actually used.
      // Where the weight's floor was lowered below min_filter (max_steady_std), the first 1 / weight pairs
      // are averaged equally (weight 1 / n): the first pair's weight 1 would otherwise decay only as
      // (1 - a)^n, and at a weight of 0.01 the mean would need about 260 pairs to settle (filteredStd within
      // 1.25 of steadyFilteredStd) instead of about 130, more than the loop's budget left after the approach.
      // Not above min_filter: with the equal start on every sample (and max_steady_std 0.4 um) the bank's
      // Solvay and Klimt starts stopped earlier and less precisely (19 and 18 of 20 within the tolerances,
      // against 20 and 19).
      double a = have_filtered_ ? filterWeight() : 1.0;
      if (have_filtered_ && options_.filter == 0 && a < options_.min_filter)
        a = std::max(a, 1.0 / (filtered_pairs_ + 1));
      if (have_error_) {
        const double d2 = (e - error_) * (e - error_);
        const double fixed = options_.filter > 0 ? options_.filter : 0.3;
        change_square_ = changes_ == 0 ? d2 : (1 - fixed) * change_square_ + fixed * d2;
        ++changes_;
        ++noise_changes_;
        const double r = std::max(1.0 / noise_changes_, options_.noise_rate);
        noise_square_ = (1 - r) * noise_square_ + r * d2;
      }
      focus_error_ = f;
      error_ = e;
      have_error_ = true;
      filtered_ = have_filtered_ ? (1 - a) * filtered_ + a * e : e;
      have_filtered_ = true;
      ++filtered_pairs_;
      w_adjacent_ = (1 - a) * (1 - a) * w_adjacent_ + (1 - a) * w_last_ * a;
      w_square_ = (1 - a) * (1 - a) * w_square_ + a * a;
      w_last_ = a;
      paired = true;
    }
  }
  last_sample_ = sample;
  last_parity_ = parity;
  return paired;
}

void DepthFeature::equations(FeatureEquations* out) const {
  out->JtJ.setZero();
  out->Jte.setZero();
  out->squared_error = 0;
  out->count = 0;
  out->noise = changes_ > 0 ? std::sqrt(0.5 * change_square_) : 0.0;
  if (!have_error_) return;
  out->JtJ(2, 2) = 1;
  out->Jte(2) = error_;
  out->squared_error = error_ * error_;
  out->count = 1;
}

}  // namespace semvs
