// The velocity of a point during a frame's scan from its positions: the steps of a stage commanded once a
// frame (recovered exactly when the steps follow a quadratic in time, and without the smooth fit's bias on
// a sine), the smooth path's slope (exact on a cubic path), lost frames left out, too few positions nan.
#include "semvs/tracking/positions_velocity.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>

namespace semvs {
namespace {

// Frames of `period` seconds scanned back to back from t = 0; the velocity steps v(k) at each scan start
// (frame 0 at rest when `first_at_rest`); positions at mid-scan, the integral of the steps.
PositionTrack stepsTrack(int frames, double period, const std::function<Eigen::Vector2d(int)>& v,
                         bool first_at_rest) {
  PositionTrack t;
  t.first_at_rest = first_at_rest;
  Eigen::Vector2d p(3e-6, -2e-6);  // at the first scan start
  for (int k = 0; k < frames; ++k) {
    const Eigen::Vector2d vk = k == 0 && first_at_rest ? Eigen::Vector2d::Zero() : v(k);
    t.starts.push_back(k * period);
    t.mids.push_back((k + 0.5) * period);
    t.positions.push_back(p + 0.5 * period * vk);
    p += period * vk;
  }
  return t;
}

TEST(PositionsVelocity, StepsFollowingAQuadraticAreRecoveredExactlyFromFivePositions) {
  const double T = 0.22;
  const auto v = [T](int k) {
    const double t = (k + 0.5) * T;
    return Eigen::Vector2d(12e-6 - 3e-6 * t + 0.8e-6 * t * t, -5e-6 + 2e-6 * t);
  };
  const PositionTrack track = stepsTrack(20, T, v, false);
  for (int j = 3; j < 17; ++j) {
    EXPECT_LT((stepVelocity(track, j, j - 2, j + 2) - v(j)).norm(), 1e-15) << "frame " << j;
    EXPECT_LT((stepVelocity(track, j, j - 3, j) - v(j)).norm(), 1e-15) << "frame " << j;  // one-sided
  }
}

// A 20 um/s sine of 6 s period, one step a frame of 0.22 s: the smooth slope is 0.45 % short of the
// frame's step (0.45 %), which the tilts would read as 0.15 deg at 1000x and 5 deg; the steps' fit is off
// by 0.017 % at worst (the quadratic leaves the sine's third-order term), 26 times closer.
TEST(PositionsVelocity, OnASineTheStepsFitIsFarCloserThanTheSmoothSlopeToTheFramesOwnVelocity) {
  const double T = 0.22, w = 2 * M_PI / 6;
  const auto v = [&](int k) { return Eigen::Vector2d(20e-6 * std::cos(w * k * T), 0); };
  const PositionTrack track = stepsTrack(40, T, v, false);
  double worst_steps = 0, worst_smooth = 0;
  for (int j = 3; j < 37; ++j) {
    worst_steps = std::max(worst_steps, (stepVelocity(track, j, j - 2, j + 2) - v(j)).norm());
    worst_smooth = std::max(worst_smooth, (smoothPathVelocity(track, j, j - 2, j + 2) - v(j)).norm());
  }
  std::printf("worst error: steps %.3g %%, smooth %.3g %%\n", worst_steps / 20e-6 * 100,
              worst_smooth / 20e-6 * 100);
  EXPECT_GT(worst_smooth, 0.004 * 20e-6);
  EXPECT_LT(worst_steps, 0.0002 * 20e-6);
  EXPECT_LT(worst_steps, worst_smooth / 20);
}

// A motion that starts after a reference at rest: a step from 0 at frame 1, exact with first_at_rest.
TEST(PositionsVelocity, AMotionStartingAfterAReferenceAtRestIsAStepFromZero) {
  const auto v = [](int) { return Eigen::Vector2d(20e-6, -4e-6); };
  const PositionTrack track = stepsTrack(6, 0.2, v, true);
  EXPECT_LT((stepVelocity(track, 1, 0, 3) - v(1)).norm(), 1e-15);
  PositionTrack moving = track;
  moving.first_at_rest = false;  // a quadratic through a step from 0: off
  EXPECT_GT((stepVelocity(moving, 1, 0, 3) - v(1)).norm(), 1e-7);
}

// A stage that ramps each step at its acceleration limit: from rest to 20 um/s at 1e-2 m/s^2 it falls 20 nm
// behind an instantaneous step, 0.18 um/s over half a 0.22 s frame unless the lag is modelled.
TEST(PositionsVelocity, TheRampsLagAtTheAccelerationLimitIsTakenOut) {
  const double T = 0.22, a = 1e-2;
  const auto v = [](int k) { return Eigen::Vector2d(k == 0 ? 0 : 20e-6 - 1e-6 * k, 3e-6 * (k > 0)); };
  PositionTrack track;
  track.first_at_rest = true;
  Eigen::Vector2d p = Eigen::Vector2d::Zero(), previous = Eigen::Vector2d::Zero();
  for (int k = 0; k < 8; ++k) {
    const Eigen::Vector2d dv = v(k) - previous;
    const double ramp = dv.norm() / a;  // the ramp's time, within the first half of the frame
    track.starts.push_back(k * T), track.mids.push_back((k + 0.5) * T);
    // Over the ramp the velocity goes linearly from the previous step's to this one's.
    track.positions.push_back(p + previous * ramp + 0.5 * dv * ramp + v(k) * (0.5 * T - ramp));
    p += previous * ramp + 0.5 * dv * ramp + v(k) * (T - ramp);
    previous = v(k);
  }
  const double instantaneous = (stepVelocity(track, 1, 0, 3) - v(1)).norm();
  track.max_acceleration = a;
  const double ramped = (stepVelocity(track, 1, 0, 3) - v(1)).norm();
  std::printf("frame 1: %.3g um/s off with instantaneous steps, %.3g with the ramps\n", instantaneous * 1e6,
              ramped * 1e6);
  EXPECT_GT(instantaneous, 0.1e-6);
  EXPECT_LT(ramped, 1e-9);
  for (int j = 2; j < 6; ++j) EXPECT_LT((stepVelocity(track, j, j - 2, j + 2) - v(j)).norm(), 1e-9) << j;
}

TEST(PositionsVelocity, TheSmoothSlopeIsExactOnACubicPath) {
  PositionTrack t;
  const auto p = [](double s) { return Eigen::Vector2d(1e-6 * s * s * s - 2e-6 * s, 4e-6 * s * s); };
  for (int k = 0; k < 9; ++k)
    t.mids.push_back(0.3 * k), t.starts.push_back(0.3 * k - 0.1), t.positions.push_back(p(0.3 * k));
  const double s = 0.3 * 4;
  EXPECT_LT((smoothPathVelocity(t, 4, 2, 6) - Eigen::Vector2d(3e-6 * s * s - 2e-6, 8e-6 * s)).norm(), 1e-15);
}

TEST(PositionsVelocity, LostFramesAreLeftOutAndTooFewPositionsGiveNan) {
  const double T = 0.22;
  const auto v = [T](int k) { return Eigen::Vector2d(5e-6 + 1e-6 * (k + 0.5) * T, 0); };
  PositionTrack track = stepsTrack(10, T, v, false);
  track.positions[6] = Eigen::Vector2d::Constant(NAN);  // lost: its step still counts through the fit
  EXPECT_LT((stepVelocity(track, 5, 3, 7) - v(5)).norm(), 1e-15);
  EXPECT_LT((smoothPathVelocity(track, 5, 3, 7) - v(5)).norm(), 1e-14);      // linear steps: a quadratic path
  track.positions[4] = track.positions[7] = Eigen::Vector2d::Constant(NAN);  // frame 3 alone besides 5
  EXPECT_TRUE(std::isnan(stepVelocity(track, 5, 3, 7).x()));
  EXPECT_TRUE(std::isnan(smoothPathVelocity(track, 5, 3, 7).x()));
}

}  // namespace
}  // namespace semvs
