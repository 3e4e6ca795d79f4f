#include "semvs/autofocus/dynamic_autofocus.hpp"

#include "semvs/features/sharpness.hpp"

#include <algorithm>
#include <cmath>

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
  if (!(max_offset_dof > 0)) throw Error("DynamicAutofocusOptions.max_offset_dof must be > 0");
  if (!(max_speed > 0)) throw Error("DynamicAutofocusOptions.max_speed must be > 0 (m/s)");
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
  d_ = 1, phase_ = 1;
  if (o_.update == DynamicAutofocusOptions::Update::kModel) {
    // Three frames at theta0, theta0 - h, theta0 + h measure the curvature of log-sharpness.
    const double h = o_.calibration_step_dof * dof;
    calib_wd_[0] = theta_, calib_wd_[1] = clampWd(theta_ - h), calib_wd_[2] = clampWd(theta_ + h);
    calib_ = 3;
    wd_set_ = calib_wd_[0];
    return wd_set_;
  }
  calib_ = 0;
  // Algorithm 1, lines 1-11: the first frame at theta + d dtheta.
  wd_set_ = clampWd(theta_ + d_ * dtheta_);
  return wd_set_;
}

double DynamicAutofocus::startPair(double next_scan_mid) {
  // Lines 25-27: a new random evaluation direction, then scan at theta + d dtheta.
  d_ = (rng_() & 1u) ? 1 : -1;
  phase_ = 1;
  wd_set_ = clampWd(predictedTheta(next_scan_mid) + d_ * dtheta_);
  return wd_set_;
}

double DynamicAutofocus::calibrate(double sharpness, double timestamp, double next_scan_mid) {
  const int i = 3 - calib_;
  calib_wd_[i] = wd_set_;
  calib_s_[i] = sharpness;
  if (--calib_ > 0) {
    wd_set_ = calib_wd_[i + 1];
    return wd_set_;
  }
  // ln S = a + b u + c u^2 through u = 0, -1, +1 (u = (W - theta0) / h): c = -h^2 / (2 w^2) for the width w.
  const double h = 0.5 * (calib_wd_[2] - calib_wd_[1]);
  const double prior = 1.5 * dof_;  // used only if the fit is flat or opens upwards (noise, far defocus)
  double width = prior, vertex = calib_wd_[0];
  if (h > 0 && calib_s_[0] > 0 && calib_s_[1] > 0 && calib_s_[2] > 0) {
    const double l0 = std::log(calib_s_[0]), lm = std::log(calib_s_[1]), lp = std::log(calib_s_[2]);
    const double c = 0.5 * (lp + lm - 2 * l0), b = 0.5 * (lp - lm);
    if (c < 0) {
      width = std::sqrt(-h * h / (2 * c));
      vertex = calib_wd_[0] + h * std::min(std::max(-b / (2 * c), -1.0), 1.0);
    }
  }
  // The model only has to hold near the peak; keep the width within physical reason.
  width_ = std::min(std::max(width, 0.5 * dof_), 4 * dof_);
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
    // Alpha-beta filter on (focus, velocity), innovation -offset relative to the prediction.
    theta_ = predictedTheta(timestamp) - o_.position_gain * offset;
    if (o_.predict_velocity && pair_time > 0)
      velocity_ =
          std::min(std::max(velocity_ - o_.velocity_gain * offset / pair_time, -o_.max_speed), o_.max_speed);
  }
  theta_ = clampWd(theta_);
  theta_time_ = timestamp;
  ++updates_;
  return startPair(next_scan_mid);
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
    st = microscope.acquire(&frame);
    if (!st)
      return stop(
          st.code() == StatusCode::kTimeout ? AutofocusStop::kFrameTimeout : AutofocusStop::kAcquireFailed,
          st);
    last_good = microscope.workingDistance();
    ++r.frames_used;
    const double s = normalizedVariance(frame.image, options.roi);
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
    r.sharpness = std::max(r.sharpness, s);
    if (hook) hook(frame, sample);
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
