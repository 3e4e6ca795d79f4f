#include "semvs/autofocus/dynamic_autofocus.hpp"

#include "semvs/autofocus/focus_probe.hpp"
#include "semvs/features/sharpness.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace semvs {

void DynamicAutofocusOptions::validate() const {
  scale.validate();
  if (!(alpha > 0) || !std::isfinite(alpha)) throw Error("DynamicAutofocusOptions.alpha must be > 0");
  if (!(beta1 >= 0 && beta1 < 1)) throw Error("DynamicAutofocusOptions.beta1 must be in [0, 1)");
  if (!(beta2 >= 0 && beta2 < 1)) throw Error("DynamicAutofocusOptions.beta2 must be in [0, 1)");
  if (!(epsilon > 0)) throw Error("DynamicAutofocusOptions.epsilon must be > 0");
  if (!(theta_unit > 0)) throw Error("DynamicAutofocusOptions.theta_unit must be > 0 (metres)");
  if (!(dtheta >= 0) || !std::isfinite(dtheta))
    throw Error("DynamicAutofocusOptions.dtheta must be >= 0 (metres)");
  if (dtheta == 0 && !(dtheta_dof > 0 && dtheta_dof <= 0.25))
    throw Error("DynamicAutofocusOptions.dtheta_dof must be in (0, 0.25] (dtheta at least 4x below the DOF)");
  if (roi.width < 0 || roi.height < 0)
    throw Error("DynamicAutofocusOptions.roi must have a non-negative size");
  if (!(velocity_gain >= 0 && velocity_gain < 1))
    throw Error("DynamicAutofocusOptions.velocity_gain must be in [0, 1)");
  if (!(position_gain > 0 && position_gain <= 1))
    throw Error("DynamicAutofocusOptions.position_gain must be in (0, 1]");
  if (!(calibration_step_dof > 0 && calibration_step_dof <= 2))
    throw Error("DynamicAutofocusOptions.calibration_step_dof must be in (0, 2]");
  if (calibration_widen_dof.size() > 3)
    throw Error("DynamicAutofocusOptions.calibration_widen_dof holds at most 3 steps");
  double previous = calibration_step_dof;
  for (double h : calibration_widen_dof) {
    if (!(h > previous && h <= 20))
      throw Error(
          "DynamicAutofocusOptions.calibration_widen_dof must grow from calibration_step_dof, each at most "
          "20 DOF");
    previous = h;
  }
  if (!(curvature_sigmas >= 0) || !std::isfinite(curvature_sigmas))
    throw Error("DynamicAutofocusOptions.curvature_sigmas must be >= 0");
  if (!(max_width_dof >= 4) || !std::isfinite(max_width_dof))
    throw Error("DynamicAutofocusOptions.max_width_dof must be >= 4");
  if (lock_window < 0 || lock_window > 64)
    throw Error("DynamicAutofocusOptions.lock_window must be in 0..64");
  if (!(lock_drop_dof > 0) || !std::isfinite(lock_drop_dof))
    throw Error("DynamicAutofocusOptions.lock_drop_dof must be > 0");
  if (lock_pairs < 1) throw Error("DynamicAutofocusOptions.lock_pairs must be >= 1");
  if (!(max_offset_dof > 0)) throw Error("DynamicAutofocusOptions.max_offset_dof must be > 0");
  if (!(max_speed > 0)) throw Error("DynamicAutofocusOptions.max_speed must be > 0 (m/s)");
  if (!(dither_gain >= 0) || !std::isfinite(dither_gain))
    throw Error("DynamicAutofocusOptions.dither_gain must be >= 0 (0: fixed dither)");
  if (dither_gain > 0 && filter != Filter::kKalman)
    throw Error("DynamicAutofocusOptions.dither_gain needs filter = kKalman (it follows the filter's std)");
  if (!(dtheta_min_dof > 0 && dtheta_min_dof <= 0.25))
    throw Error("DynamicAutofocusOptions.dtheta_min_dof must be in (0, 0.25]");
  if (dtheta == 0 && dither_gain > 0 && !(dtheta_min_dof <= dtheta_dof))
    throw Error("DynamicAutofocusOptions.dtheta_min_dof must be <= dtheta_dof");
  if (!(process_noise_min > 0 && process_noise_min <= process_noise && process_noise <= process_noise_max) ||
      !std::isfinite(process_noise_max))
    throw Error(
        "DynamicAutofocusOptions.process_noise must be within 0 < process_noise_min <= process_noise <= "
        "process_noise_max (m^2/s^3)");
  if (!(process_noise_rate >= 0 && process_noise_rate <= 1))
    throw Error("DynamicAutofocusOptions.process_noise_rate must be in [0, 1]");
  if (!(log_sharpness_noise > 0) || !std::isfinite(log_sharpness_noise))
    throw Error("DynamicAutofocusOptions.log_sharpness_noise must be > 0");
  if (!(noise_rate >= 0 && noise_rate <= 1))
    throw Error("DynamicAutofocusOptions.noise_rate must be in [0, 1]");
  if (measure != SharpnessMeasure::kNormalizedVariance && measure != SharpnessMeasure::kNormalizedTenengrad)
    throw Error("DynamicAutofocusOptions.measure must be kNormalizedVariance or kNormalizedTenengrad");
  frame_check.validate();
  if (max_reacquisitions < 0) throw Error("DynamicAutofocusOptions.max_reacquisitions must be >= 0");
}

DynamicAutofocusOptions paperOptions() {
  return DynamicAutofocusOptions{};
}

DynamicAutofocusOptions improvedOptions() {
  DynamicAutofocusOptions o;
  o.update = DynamicAutofocusOptions::Update::kModel;
  o.predict_velocity = true;
  o.dtheta = 0;
  o.dtheta_dof = 1.0 / 8;
  o.filter = DynamicAutofocusOptions::Filter::kKalman;
  // 0.87 minimises the scanned error for a filter whose std is right; 1.0 keeps the probing up when the
  // filter is over-confident (noisier images than the noise estimate has seen, a width off by the start's
  // noise): on a 512x384 fake SEM, 0.87 leaves a static sample 5 um off on average, 1.0 within 4 um.
  o.dither_gain = 1.0;
  o.dtheta_min_dof = 1.0 / 32;
  o.process_noise_rate = 0.03;
  // Every frame counts: the start's outer frames at 8 um instead of 13 um (a noisier width, which the
  // Kalman gain tolerates, for 1 um^2 less on the scanned error's mean square over 200 frames).
  o.calibration_step_dof = 0.25;
  o.measure = SharpnessMeasure::kNormalizedTenengrad;
  return o;
}

double dynamicSharpness(const DynamicAutofocusOptions& options, const cv::Mat& image) {
  return sharpness(options.measure, image, options.roi);
}

DynamicAutofocusOptions alphaBetaOptions() {
  DynamicAutofocusOptions o;
  o.update = DynamicAutofocusOptions::Update::kModel;
  o.predict_velocity = true;
  o.dtheta = 0;
  o.dtheta_dof = 1.0 / 8;
  return o;
}

DynamicAutofocus::DynamicAutofocus(const DynamicAutofocusOptions& options) : o_(options), rng_(options.seed) {
  o_.validate();
}

double DynamicAutofocus::clampWd(double wd) const {
  return std::min(std::max(wd, wd_min_), wd_max_);
}

double DynamicAutofocus::predictedTheta(double t) const {
  return clampWd(theta_ + velocity_ * (t - theta_time_));
}

double DynamicAutofocus::start(double theta0, double dof, double wd_min, double wd_max, double t0) {
  if (!(dof > 0) || !(wd_max > wd_min))
    throw Error("DynamicAutofocus::start: need dof > 0 and wd_max > wd_min");
  wd_min_ = wd_min, wd_max_ = wd_max, dof_ = dof;
  dtheta_ = o_.dtheta > 0 ? o_.dtheta : o_.dtheta_dof * dof;
  theta_ = clampWd(theta0);
  theta_time_ = t0;
  velocity_ = 0, m_ = 0, v_ = 0, updates_ = 0, width_ = 0;
  // The start's three frames place the focus within a fraction of the DOF; the velocity is unknown
  // (a quarter of a DOF per second a priori), so the first pairs dither wider and learn it.
  resetTrackCovariance();
  q_ = o_.process_noise, noise_var_ = o_.log_sharpness_noise * o_.log_sharpness_noise;
  sums_ = 0, last_sum_[0] = last_sum_[1] = 0, last_pair_time_ = 0, noise_samples_ = 0;
  d_ = 1, phase_ = 1;
  refused_ = false;
  reacquisitions_ = 0;
  if (o_.update == DynamicAutofocusOptions::Update::kModel) return beginCalibration(theta_);
  calib_ = 0;
  // Algorithm 1, lines 1-11: the first frame at theta + d dtheta.
  wd_set_ = clampWd(theta_ + d_ * dtheta_);
  return wd_set_;
}

void DynamicAutofocus::resetTrackCovariance() {
  p_zz_ = std::pow(dof_ / 8, 2), p_zv_ = 0, p_vv_ = std::pow(dof_ / 4, 2);
}

double DynamicAutofocus::beginCalibration(double theta0) {
  // Three frames at theta0, theta0 - h, theta0 + h measure the curvature of log-sharpness.
  const double h = calibrationStep(0);
  theta_ = theta0_ = clampWd(theta0);
  calib_wd_[0] = theta_, calib_wd_[1] = clampWd(theta_ - h), calib_wd_[2] = clampWd(theta_ + h);
  calib_ = 3, calib_level_ = 0, calib_index_ = 0;
  lock_n_ = lock_head_ = lock_low_ = 0;
  wd_set_ = calib_wd_[0];
  return wd_set_;
}

bool DynamicAutofocus::lostLock(double l) {
  if (o_.lock_window == 0) return false;
  double best = -HUGE_VAL, best_theta = theta_;
  for (int k = 0; k < lock_n_; ++k)
    if (lock_l_[k] > best) best = lock_l_[k], best_theta = lock_theta_[k];
  // Only where the drop stands above the noise: the best of the window sits about 2 std of a pair's mean
  // (0.7 sigma) above the curve, so 5 sigma leaves some 3 std of margin. On a wide curve (sparse particles:
  // 0.008 at 1.5 DOF, 3 sigma) the window's noise alone tripped it, and the run went back to its start
  // again and again (scanned std 31 -> 62 um at 10 um/s): there the lock is not observable and not tested.
  // The configured noise, not the online estimate: on the approach from far out the pairs' sums change fast,
  // the estimate grew twentyfold, and the test switched itself off just when the run walked (3 mm at 40
  // um/s).
  const double drop = std::pow(o_.lock_drop_dof * dof_, 2) / (2 * width_ * width_);
  if (drop < 5 * o_.log_sharpness_noise) return false;
  lock_low_ = lock_n_ > 0 && l < best - drop ? lock_low_ + 1 : 0;
  lock_l_[lock_head_] = l, lock_theta_[lock_head_] = theta_;
  lock_head_ = (lock_head_ + 1) % o_.lock_window;
  lock_n_ = std::min(lock_n_ + 1, o_.lock_window);
  if (lock_low_ < o_.lock_pairs) return false;
  // Lost: no velocity, the prior covariance, the start's frames at the best pair's estimate.
  ++reacquisitions_;
  velocity_ = 0;
  resetTrackCovariance();
  sums_ = 0;
  beginCalibration(best_theta);
  return true;
}

double DynamicAutofocus::startPair(double next_scan_mid) {
  // Lines 25-27: a new random evaluation direction, then scan at theta + d dtheta.
  d_ = (rng_() & 1u) ? 1 : -1;
  phase_ = 1;
  if (o_.dither_gain > 0) {
    // The focus std predicted for the middle of the coming pair, propagated with the filter's model.
    const double dt = std::max(0.0, next_scan_mid - theta_time_ + 0.5 * last_pair_time_);
    double pzz, pzv, pvv;
    predictCovariance(dt, &pzz, &pzv, &pvv);
    const double p = pzz;
    const double lo = o_.dtheta_min_dof * dof_, hi = o_.dtheta > 0 ? o_.dtheta : o_.dtheta_dof * dof_;
    dtheta_ = std::min(std::max(o_.dither_gain * std::sqrt(std::max(p, 0.0)), lo), hi);
  }
  wd_set_ = clampWd(predictedTheta(next_scan_mid) + d_ * dtheta_);
  return wd_set_;
}

double DynamicAutofocus::calibrationStep(int level) const {
  return (level == 0 ? o_.calibration_step_dof : o_.calibration_widen_dof[static_cast<size_t>(level - 1)]) *
         dof_;
}

bool DynamicAutofocus::levelCurvature(int level, double sigmas, double* width, double* vertex) const {
  // ln S = a + b u + c u^2 through u = 0, -1, +1 (u = (W - theta0) / h): c = -h^2 / (2 w^2) for the width w.
  const int m = 2 * level + 1, p = 2 * level + 2;
  const double h = 0.5 * (calib_wd_[p] - calib_wd_[m]);
  if (!(h > 0 && calib_s_[0] > 0 && calib_s_[m] > 0 && calib_s_[p] > 0)) return false;
  const double l0 = std::log(calib_s_[0]), lm = std::log(calib_s_[m]), lp = std::log(calib_s_[p]);
  const double c = 0.5 * (lp + lm - 2 * l0), b = 0.5 * (lp - lm);
  // c's std from the per-frame noise of ln S: var(0.5 (lp + lm - 2 l0)) = 1.5 sigma^2; b's: 0.5 sigma^2.
  const double sigma = o_.log_sharpness_noise;
  if (!(c < -sigmas * std::sqrt(1.5) * sigma) || !(c < 0)) {
    // No curvature, but one side sharper above the noise: theta0 is on the flank (from 3 DOF out on gold,
    // the 3-DOF step's far frame is as blurred as theta0's and c is positive): the focus is that way.
    if (!(sigmas > 0 && std::abs(b) > sigmas * std::sqrt(0.5) * sigma)) return false;
    *width = 0;
    *vertex = calib_wd_[0] + (b > 0 ? h : -h);
    return true;
  }
  // A vertex beyond the step's frames means theta0 is on the curve's flank, where ln S is not the peak's
  // quadratic (convex further out): the curvature is then no measure of the width (from 0.9 DOF out on gold,
  // a 1-DOF step reads 3.8 DOF for 1.4, and the overcorrecting steps walked the focus 1 mm away). The
  // prior width is kept (*width = 0) and the vertex is the sharper side.
  const double u = -b / (2 * c);
  *width = std::abs(u) <= 1 ? std::sqrt(-h * h / (2 * c)) : 0.0;
  *vertex = calib_wd_[0] + h * std::min(std::max(u, -1.0), 1.0);
  return true;
}

double DynamicAutofocus::calibrate(double sharpness, double timestamp, double next_scan_mid) {
  calib_wd_[calib_index_] = wd_set_;
  calib_s_[calib_index_] = sharpness;
  ++calib_index_;
  if (--calib_ > 0) {
    wd_set_ = calib_wd_[calib_index_];
    return wd_set_;
  }
  double width = 0, vertex = theta0_;
  const int levels = 1 + static_cast<int>(o_.calibration_widen_dof.size());
  if (!levelCurvature(calib_level_, o_.curvature_sigmas, &width, &vertex)) {
    if (calib_level_ + 1 < levels) {
      // Not above the noise: the next step out, two frames.
      ++calib_level_;
      const double h = calibrationStep(calib_level_);
      calib_wd_[calib_index_] = clampWd(theta0_ - h), calib_wd_[calib_index_ + 1] = clampWd(theta0_ + h);
      calib_ = 2;
      wd_set_ = calib_wd_[calib_index_];
      return wd_set_;
    }
    if (levels > 1) {
      // No step showed a curvature: the sample does not tell its focus here. Hold theta0.
      refused_ = true;
      theta_ = theta0_;
      theta_time_ = timestamp;
      wd_set_ = theta0_;
      return wd_set_;
    }
    // Without widening (the earlier variants): any downward curvature, else the prior width at theta0.
    if (!levelCurvature(0, 0.0, &width, &vertex)) width = 0, vertex = theta0_;
  }
  if (width == 0) width = 1.5 * dof_;  // the prior: gold's curve at 1000x
  // The model only has to hold near the peak; keep the width within physical reason.
  width_ = std::min(std::max(width, 0.5 * dof_), (levels > 1 ? o_.max_width_dof : 4.0) * dof_);
  theta_ = clampWd(vertex);
  theta_time_ = timestamp;
  return startPair(next_scan_mid);
}

double DynamicAutofocus::update(double sharpness, double timestamp, double next_scan_mid) {
  if (calib_ > 0) return calibrate(sharpness, timestamp, next_scan_mid);
  if (phase_ == 1) {  // lines 15-18: f(theta + d dtheta), then scan at theta - d dtheta
    f_first_ = sharpness;
    phase_ = 2;
    wd_set_ = clampWd(predictedTheta(next_scan_mid) - d_ * dtheta_);
    return wd_set_;
  }
  const double pair_time = timestamp - theta_time_;
  if (o_.update == DynamicAutofocusOptions::Update::kAdam) {
    // Lines 20-24: centred difference over the pair (Eq. 6), gradient of -f (Eq. 7) per theta unit, Adam.
    const double derivative = (f_first_ - sharpness) / (2 * d_ * dtheta_) * o_.theta_unit;
    const double g = -derivative;
    m_ = o_.beta1 * m_ + (1 - o_.beta1) * g;
    v_ = o_.beta2 * v_ + (1 - o_.beta2) * g * g;
    const double step = -o_.alpha * m_ / std::sqrt(v_ + o_.epsilon) * o_.theta_unit;  // metres
    if (o_.predict_velocity) {
      theta_ = predictedTheta(timestamp) + step;
      // Integral action: a steady run of steps in one direction means the focus moves.
      if (updates_ > 0 && pair_time > 0)
        velocity_ =
            std::min(std::max(velocity_ + o_.velocity_gain * step / pair_time, -o_.max_speed), o_.max_speed);
    } else {
      theta_ += step;
    }
  } else {
    // The pair's log-sharpness slope; with the log-quadratic model its offset from the peak is -w^2 slope.
    const double slope =
        f_first_ > 0 && sharpness > 0 ? (std::log(f_first_) - std::log(sharpness)) / (2 * d_ * dtheta_) : 0.0;
    const double limit = o_.max_offset_dof * dof_;
    const double offset = std::min(std::max(-width_ * width_ * slope, -limit), limit);  // theta - focus
    if (o_.filter == DynamicAutofocusOptions::Filter::kKalman && pair_time > 0 && f_first_ > 0 &&
        sharpness > 0) {
      theta_ = predictedTheta(timestamp);
      kalmanUpdate(offset, std::log(f_first_) + std::log(sharpness), pair_time);
      // The pair's mean log-sharpness, its dither's loss added back.
      const double l =
          0.5 * (std::log(f_first_) + std::log(sharpness)) + dtheta_ * dtheta_ / (2 * width_ * width_);
      if (lostLock(l)) {
        theta_time_ = timestamp;
        ++updates_;
        return wd_set_;
      }
    } else {
      // Alpha-beta filter on (focus, velocity), innovation -offset relative to the prediction.
      theta_ = predictedTheta(timestamp) - o_.position_gain * offset;
      if (o_.predict_velocity && pair_time > 0)
        velocity_ = std::min(std::max(velocity_ - o_.velocity_gain * offset / pair_time, -o_.max_speed),
                             o_.max_speed);
    }
    last_pair_time_ = pair_time;
  }
  theta_ = clampWd(theta_);
  theta_time_ = timestamp;
  ++updates_;
  return startPair(next_scan_mid);
}

void DynamicAutofocus::predictCovariance(double dt, double* pzz, double* pzv, double* pvv) const {
  // P' = F P F^T + Q: constant velocity driven by white acceleration of density q (without velocity
  // prediction, a random walk of the focus).
  const double vel = o_.predict_velocity ? 1.0 : 0.0, q = q_;
  *pzz = p_zz_ + vel * (2 * dt * p_zv_ + dt * dt * p_vv_) + q * dt * dt * dt / 3;
  *pzv = p_zv_ + vel * dt * p_vv_ + q * dt * dt / 2;
  *pvv = p_vv_ + q * dt;
}

void DynamicAutofocus::kalmanUpdate(double offset, double log_sum, double pair_time) {
  // Prediction over the pair (theta_ already holds the predicted focus).
  double pzz, pzv, pvv;
  predictCovariance(pair_time, &pzz, &pzv, &pvv);
  // The pair's slope is (l1 - l2) / (2 d dtheta), each l with noise variance sigma^2, and the offset is
  // -w^2 slope: R = w^4 sigma^2 / (2 dtheta^2). The smaller the dither, the noisier the offset.
  const double w2 = width_ * width_;
  const double r = w2 * w2 * noise_var_ / (2 * dtheta_ * dtheta_);
  const double innovation = -offset;  // the measured focus minus the predicted one
  const double s = pzz + r;
  const double kz = pzz / s, kv = (o_.predict_velocity ? 1.0 : 0.0) * pzv / s;
  theta_ += kz * innovation;
  velocity_ = std::min(std::max(velocity_ + kv * innovation, -o_.max_speed), o_.max_speed);
  p_zz_ = (1 - kz) * pzz;
  p_zv_ = (1 - kz) * pzv;
  p_vv_ = std::max(pvv - kv * pzv, 0.0);
  // Covariance matching: a normalised innovation above 1 on average means the sample moves more than the
  // model allows (or it starts to), so q grows; below 1, q shrinks and the filter narrows. Capped at 9 so
  // that one outlier does not blow it up.
  const double nis = std::min(innovation * innovation / s, 9.0);
  q_ = std::min(std::max(q_ * std::exp(o_.process_noise_rate * (nis - 1)), o_.process_noise_min),
                o_.process_noise_max);
  // The pair's log-sharpness sum is 2 c - (e^2 + dtheta^2) / w^2 (c the peak's log, e the defocus of the
  // pair's centre), each with noise variance 2 sigma^2. Corrected for the dither, its second difference over
  // three pairs has variance 12 sigma^2 and is blind to a steady drift of the peak (the brightness changes
  // with the working distance, so c drifts while the sample moves). Capped so that a jump of the peak (a new
  // region, a brightness step) does not count fully.
  const double sum = log_sum + dtheta_ * dtheta_ / w2;
  if (sums_ >= 2) {
    // A running mean over the first samples (so the prior is forgotten at once), then exponential.
    ++noise_samples_;
    const double d = sum - 2 * last_sum_[1] + last_sum_[0];
    const double d2 = d * d / 12;
    const double k = std::max(1.0 / noise_samples_, o_.noise_rate);
    noise_var_ = (1 - k) * noise_var_ + k * (noise_samples_ > 3 ? std::min(d2, 9 * noise_var_) : d2);
  }
  last_sum_[0] = last_sum_[1], last_sum_[1] = sum;
  ++sums_;
}

DynamicResult runDynamicAutofocus(Microscope& microscope, const DynamicAutofocusOptions& options,
                                  const DynamicRunOptions& run, const DynamicFrameHook& hook) {
  options.validate();
  if (run.frames < 2) throw Error("DynamicRunOptions.frames must be >= 2 (one derivative takes two frames)");
  if (!(run.initial_theta >= 0))
    throw Error("DynamicRunOptions.initial_theta must be >= 0 (metres; 0: current)");
  const double dof = options.scale.resolve(microscope);
  const MicroscopeLimits& lim = microscope.limits();
  DynamicAutofocus af(options);
  DynamicResult out;
  AutofocusResult& r = out.summary;
  r.trace.reserve(static_cast<size_t>(run.frames));
  out.theta.reserve(static_cast<size_t>(run.frames));
  out.velocity.reserve(static_cast<size_t>(run.frames));

  double last_good = microscope.workingDistance();
  const double theta0 = run.initial_theta > 0 ? run.initial_theta : last_good;
  auto stop = [&](AutofocusStop why, const Status& st) {
    r.stop = why;
    r.status = st;
    r.converged = false;
    const Status back =
        microscope.workingDistance() == last_good ? Status::ok() : microscope.setWorkingDistance(last_good);
    r.restored = back.isOk() && microscope.workingDistance() == last_good;
    r.working_distance = microscope.workingDistance();
    return out;
  };

  // The start time only anchors the velocity prediction, which is zero until the first update has set the
  // anchor to a frame's timestamp.
  double wd = af.start(theta0, dof, lim.working_distance_min, lim.working_distance_max, 0.0);
  Status st = microscope.setWorkingDistance(wd);
  if (!st) return stop(AutofocusStop::kSetFailed, st);
  Frame frame;
  for (int i = 0; i < run.frames; ++i) {
    bool lost_texture = false;
    st = acquireTextured(microscope, options.frame_check, options.max_reacquisitions, &frame, &r.lost_frames,
                         &lost_texture);
    if (!st) return stop(lost_texture ? AutofocusStop::kLostTexture : acquireFailureStop(microscope, st), st);
    last_good = microscope.workingDistance();
    ++r.frames_used;
    const double s = dynamicSharpness(options, asMat(frame.image));
    if (!std::isfinite(s))
      return stop(AutofocusStop::kNumericalFailure,
                  Status(StatusCode::kNumericalFailure, "sharpness is not finite"));
    wd = af.update(s, frame.timestamp, frame.timestamp + 0.5 * microscope.frameTime());

    FocusSample sample;
    sample.frame = i;
    sample.timestamp = frame.timestamp;
    sample.working_distance = frame.working_distance > 0 ? frame.working_distance : last_good;
    sample.sharpness = s;
    sample.estimate = af.theta();
    r.trace.push_back(sample);
    out.theta.push_back(af.theta());
    out.velocity.push_back(af.velocity());
    out.reacquisitions = af.reacquisitions();
    r.sharpness = std::max(r.sharpness, s);
    if (hook) hook(frame, sample);
    if (af.refused()) {
      // The working distance goes back to where the run started, not to the last start frame's.
      last_good = theta0;
      char why[160];
      std::snprintf(why, sizeof why,
                    "no sharpness curvature above the noise within +-%g DOF of the start (a start far out "
                    "of focus, or a sample too faint at this scan speed)",
                    options.calibration_widen_dof.back());
      return stop(AutofocusStop::kNoFocusSignal, Status(StatusCode::kNumericalFailure, why));
    }
    if (i + 1 == run.frames) break;
    st = microscope.setWorkingDistance(wd);
    if (!st) return stop(AutofocusStop::kSetFailed, st);
  }
  // Leave the microscope at the estimate rather than on one side of the dither.
  const double final_wd = std::min(std::max(af.theta(), lim.working_distance_min), lim.working_distance_max);
  st = microscope.setWorkingDistance(final_wd);
  if (!st) return stop(AutofocusStop::kSetFailed, st);
  r.working_distance = final_wd;
  r.stop = AutofocusStop::kFinished;
  r.converged = true;
  return out;
}

}  // namespace semvs
