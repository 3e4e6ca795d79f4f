#pragma once
// Depth of the sample from its sharpness by a particle filter (Cui & Marchand, "Visual tracking and pose
// estimation in SEM", after Arulampalam et al.'s tutorial on particle filters).
//
// State S = (Z, dZ/dt): Z the sample's focus distance, the working distance at which it is in focus (metres,
// in the frame the working distance is set in; f = W - Z is the focus error of a frame scanned at W).
// Evolution (constant velocity, the paper's model):
//   Z_k = Z_{k-1} + dt v_{k-1},   v_k = alpha v_{k-1} + beta sqrt(dt) nu,   nu ~ N(0, 1)
// (beta per square root of a second, so that the process noise does not depend on the frame rate).
// Observation: the sharpness of the frame, G_k = C(W_k - Z_k + x_f) + eps, eps ~ N(0, sigma^2), where C is
// the focus curve fitted to a sweep (focus_curve_fit.hpp), x_f the sweep coordinate at which the swept sample
// was in focus (the fit's peak) and W_k the working distance the frame was scanned at. sigma is the fit's
// residual std: the sweep's frames carry the same frame noise and the same model misfit as the tracked
// ones, so the scatter of the sweep about its fit is the observation noise, measured on the data.
// Weights w_i *= exp(-(G_k - C_i)^2 / (2 sigma^2)) (the paper's exp(-tau eps) with tau = 1 / (2 sigma^2));
// systematic resampling when the effective sample size 1 / sum w_i^2 drops below resample_fraction N.
//
// The side of focus. C is even about focus: a frame at W tells |W - Z|, not its sign, and the mirror
// trajectory 2 W - Z(t) explains the frames as well as the true one. Two things break the tie:
//   - a focus wobble: frames scanned alternately at W + delta and W - delta (the Microscope's
//     setWorkingDistance). Passing each frame's own W_k to update() makes the mirror particles predict the
//     pair's sharpness the wrong way round (C(f + delta) against C(f - delta)), so they lose their weight
//     wherever C has a slope;
//   - motion continuity: the velocity in the state carries the side through the flat top of C around focus,
//     where no frame tells the sign; the estimate crosses focus when the motion does.
// Neither alone is enough: without the wobble the mirror mode is never refuted, and without the velocity a
// crossing leaves the estimate on the flat top with both signs equally likely.
//
// update() allocates nothing: the particle buffers are sized at construction and reused. Deterministic for a
// given seed.

#include "semvs/tracking/focus_curve_fit.hpp"

#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace semvs {

struct DepthFilterOptions {
  int particles = 1000;
  double velocity_persistence = 1.0;  // alpha, per update (1: constant velocity)
  double velocity_noise = 4e-6;       // beta, m/s per sqrt(s): the accelerations the motion may have
  double resample_fraction = 0.5;     // systematic resampling when ESS < this N
  // Prior: Z uniform in [initial_depth - initial_range, initial_depth + initial_range], v ~ N(0, std).
  double initial_depth = 0;
  double initial_range = 100e-6;
  double initial_velocity_std = 20e-6;
  uint64_t seed = 1;
  void validate() const;  // throws semvs::Error naming the bad field
};

// The observation model: C, x_f and sigma (see above).
struct DepthObservationModel {
  FocusCurve curve;
  double focus_coordinate = 0;  // x_f: the curve's coordinate at which the swept sample was in focus
  double sigma = 0;             // observation noise std, G units (> 0)
  // From a sweep's fit: its curve, its peak and its residual std.
  static DepthObservationModel fromFit(const FocusCurveFit& fit);
  double predict(double focus_error) const { return curve.evaluate(focus_error + focus_coordinate); }
  void validate() const;
};

struct DepthEstimate {
  double depth = 0, depth_std = 0;        // Z, metres: posterior mean and std
  double velocity = 0, velocity_std = 0;  // dZ/dt, m/s
  double effective_sample_size = 0;       // before resampling
  bool resampled = false;
  std::string summary() const;
};

class ParticleFilterDepth {
 public:
  ParticleFilterDepth(const DepthObservationModel& model, const DepthFilterOptions& options = {});

  // Draws the particles from the prior again (the same sequence for the same seed).
  void reset();
  // One frame: predicts the particles dt seconds on (dt >= 0; the time since the previous frame's scan),
  // weighs them by the frame's sharpness G scanned at working distance W, resamples if needed.
  // A non-finite G or W, or a negative dt, throws semvs::Error (the filter is left as it was).
  DepthEstimate update(double sharpness, double working_distance, double dt);

  const DepthEstimate& estimate() const { return estimate_; }
  // Posterior probability that Z < z (the sample nearer than z: f = z - Z > 0 for a frame scanned at z).
  double probabilityBelow(double z) const;
  int size() const { return static_cast<int>(z_.size()); }
  const DepthFilterOptions& options() const { return options_; }
  const DepthObservationModel& model() const { return model_; }

 private:
  void predict(double dt);
  void weigh(double sharpness, double working_distance);
  void computeEstimate();
  void resampleSystematic();

  DepthObservationModel model_;
  DepthFilterOptions options_;
  cv::RNG rng_;  // its ziggurat normals cost a third of std::normal_distribution's (the bench's hot spot)
  std::vector<double> z_, v_, w_, log_w_;  // particles, normalised weights and their logs
  std::vector<double> z_spare_, v_spare_;  // resampling targets, swapped with z_, v_
  DepthEstimate estimate_;
};

}  // namespace semvs
