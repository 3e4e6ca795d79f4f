#include "semvs/tracking/particle_filter_depth.hpp"

#include "semvs/core/status.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace semvs {
namespace {

bool finitePositive(double v) {
  return std::isfinite(v) && v > 0;
}

}  // namespace

void DepthFilterOptions::validate() const {
  if (particles < 2 || particles > 10000000)
    throw Error("DepthFilterOptions.particles: expected 2 .. 10000000, got " + std::to_string(particles));
  if (!(velocity_persistence >= 0 && velocity_persistence <= 1))
    throw Error("DepthFilterOptions.velocity_persistence: expected in [0, 1]");
  if (!(std::isfinite(velocity_noise) && velocity_noise >= 0))
    throw Error("DepthFilterOptions.velocity_noise: expected finite and >= 0 (m/s per sqrt(s))");
  if (!(resample_fraction > 0 && resample_fraction <= 1))
    throw Error("DepthFilterOptions.resample_fraction: expected in (0, 1]");
  if (!std::isfinite(initial_depth))
    throw Error("DepthFilterOptions.initial_depth: expected finite (metres)");
  if (!finitePositive(initial_range))
    throw Error("DepthFilterOptions.initial_range: expected finite and > 0 (metres)");
  if (!(std::isfinite(initial_velocity_std) && initial_velocity_std >= 0))
    throw Error("DepthFilterOptions.initial_velocity_std: expected finite and >= 0 (m/s)");
}

DepthObservationModel DepthObservationModel::fromFit(const FocusCurveFit& fit) {
  DepthObservationModel m;
  m.curve = fit.curve;
  m.focus_coordinate = fit.peak;
  m.sigma = fit.sigma;
  return m;
}

void DepthObservationModel::validate() const {
  if (!std::isfinite(focus_coordinate))
    throw Error("DepthObservationModel.focus_coordinate: expected finite");
  if (!finitePositive(sigma))
    throw Error("DepthObservationModel.sigma: expected finite and > 0 (the observation noise std)");
  if (!(curve.b[0] - 0.25 * curve.b[1] * curve.b[1] > 0) || !finitePositive(curve.scale) ||
      !std::isfinite(curve.g_scale))
    throw Error("DepthObservationModel.curve: expected a fitted curve without a pole");
}

std::string DepthEstimate::summary() const {
  char buf[160];
  std::snprintf(buf, sizeof buf, "Z %.6e +- %.2e m, dZ/dt %+.2e +- %.2e m/s, ESS %.0f%s", depth, depth_std,
                velocity, velocity_std, effective_sample_size, resampled ? " (resampled)" : "");
  return buf;
}

ParticleFilterDepth::ParticleFilterDepth(const DepthObservationModel& model,
                                         const DepthFilterOptions& options)
    : model_(model), options_(options) {
  model_.validate();
  options_.validate();
  const size_t n = static_cast<size_t>(options_.particles);
  z_.resize(n);
  v_.resize(n);
  w_.resize(n);
  log_w_.resize(n);
  z_spare_.resize(n);
  v_spare_.resize(n);
  reset();
}

void ParticleFilterDepth::reset() {
  rng_ = cv::RNG(options_.seed);
  const double lo = options_.initial_depth - options_.initial_range;
  const double hi = options_.initial_depth + options_.initial_range;
  const double w = 1.0 / static_cast<double>(z_.size());
  for (size_t i = 0; i < z_.size(); ++i) {
    z_[i] = rng_.uniform(lo, hi);
    v_[i] = rng_.gaussian(options_.initial_velocity_std);
    w_[i] = w;
    log_w_[i] = std::log(w);
  }
  computeEstimate();
  estimate_.effective_sample_size = static_cast<double>(z_.size());
  estimate_.resampled = false;
}

void ParticleFilterDepth::predict(double dt) {
  const double alpha = options_.velocity_persistence;
  const double beta = options_.velocity_noise * std::sqrt(dt);
  for (size_t i = 0; i < z_.size(); ++i) {
    z_[i] += dt * v_[i];
    v_[i] = alpha * v_[i] + rng_.gaussian(beta);
  }
}

void ParticleFilterDepth::weigh(double sharpness, double working_distance) {
  // The log-weights are kept (log_w_), so that no log is taken per particle; shifted by the largest each
  // frame, so that a frame far from every particle's prediction does not underflow every weight to zero.
  // The curve is evaluated inline in its normalised coordinate u = u_w - z / scale.
  const FocusCurve& c = model_.curve;
  const double inv_scale = 1.0 / c.scale;
  const double u_w = (working_distance + model_.focus_coordinate - c.centre) * inv_scale;
  const double inv2s2 = 0.5 / (model_.sigma * model_.sigma);
  const size_t n = z_.size();
  double max_log = -std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < n; ++i) {
    const double u = u_w - z_[i] * inv_scale;
    const double g = c.g_scale * (c.a[0] + u * (c.a[1] + u * c.a[2])) / (c.b[0] + u * (c.b[1] + u));
    const double r = sharpness - g;
    log_w_[i] -= inv2s2 * r * r;
    max_log = std::max(max_log, log_w_[i]);
  }
  double sum = 0;
  for (size_t i = 0; i < n; ++i) {
    log_w_[i] -= max_log;
    w_[i] = std::exp(log_w_[i]);
    sum += w_[i];
  }
  const double inv = 1.0 / sum, log_sum = std::log(sum);
  for (size_t i = 0; i < n; ++i) {
    w_[i] *= inv;
    log_w_[i] -= log_sum;
  }
}

void ParticleFilterDepth::computeEstimate() {
  double mz = 0, mv = 0, w2 = 0;
  for (size_t i = 0; i < z_.size(); ++i) {
    mz += w_[i] * z_[i];
    mv += w_[i] * v_[i];
    w2 += w_[i] * w_[i];
  }
  double vz = 0, vv = 0;
  for (size_t i = 0; i < z_.size(); ++i) {
    vz += w_[i] * (z_[i] - mz) * (z_[i] - mz);
    vv += w_[i] * (v_[i] - mv) * (v_[i] - mv);
  }
  estimate_.depth = mz;
  estimate_.velocity = mv;
  estimate_.depth_std = std::sqrt(vz);
  estimate_.velocity_std = std::sqrt(vv);
  estimate_.effective_sample_size = 1.0 / w2;
}

// One uniform draw u in [0, 1/N), particle j kept for every u + k/N inside its cumulative weight: the
// lowest variance of the usual schemes, O(N).
void ParticleFilterDepth::resampleSystematic() {
  const size_t n = z_.size();
  const double step = 1.0 / static_cast<double>(n);
  const double u0 = rng_.uniform(0.0, step);
  double cumulative = w_[0];
  size_t j = 0;
  for (size_t k = 0; k < n; ++k) {
    const double u = u0 + static_cast<double>(k) * step;
    while (u > cumulative && j + 1 < n) cumulative += w_[++j];
    z_spare_[k] = z_[j];
    v_spare_[k] = v_[j];
  }
  z_.swap(z_spare_);
  v_.swap(v_spare_);
  std::fill(w_.begin(), w_.end(), step);
  std::fill(log_w_.begin(), log_w_.end(), std::log(step));
}

DepthEstimate ParticleFilterDepth::update(double sharpness, double working_distance, double dt) {
  if (!std::isfinite(sharpness)) throw Error("ParticleFilterDepth::update: sharpness is not finite");
  if (!std::isfinite(working_distance))
    throw Error("ParticleFilterDepth::update: working distance is not finite");
  if (!(std::isfinite(dt) && dt >= 0))
    throw Error("ParticleFilterDepth::update: dt expected finite and >= 0 seconds");
  predict(dt);
  weigh(sharpness, working_distance);
  computeEstimate();
  estimate_.resampled = false;
  if (estimate_.effective_sample_size < options_.resample_fraction * static_cast<double>(z_.size())) {
    resampleSystematic();
    estimate_.resampled = true;
  }
  return estimate_;
}

double ParticleFilterDepth::probabilityBelow(double z) const {
  double p = 0;
  for (size_t i = 0; i < z_.size(); ++i)
    if (z_[i] < z) p += w_[i];
  return p;
}

}  // namespace semvs
