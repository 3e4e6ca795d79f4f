#pragma once
// Moving the sample during an autofocus or tracking run, for the dynamic-autofocus experiments of Kudryavtsev
// et al.: a sine velocity along a stage axis (Fig. 8, 9b) or a constant rotation about a stage axis,
// optionally about a pivot away from the sample centre so that the rotation also moves the sample along the
// beam (Fig. 10); for the tracking sequences of Cui and Marchand also ramps (constant velocities) and sums.
//
// MovingSampleMicroscope wraps a Microscope and a Stage: before each scan it commands the stage velocity for
// the middle of the coming frame, so that any autofocus method runs unchanged on a moving sample. It talks
// only to the Stage interface (a simulator or a real SmarPod). The stage's command timeout is set to a
// frame and a half, so a frame that does not come (a frame timeout) stops the stage.

#include "semvs/core/clock.hpp"
#include "semvs/devices/forwarding_microscope.hpp"
#include "semvs/devices/stage.hpp"

#include <visp3/core/vpColVector.h>

#include <Eigen/Core>

#include <limits>
#include <memory>
#include <string>
#include <vector>

namespace semvs {

// One term of a motion: a sine velocity along a stage axis, a constant rotation about one, or a ramp (a
// constant velocity along x, y, z or about z).
struct MotionTerm {
  enum class Kind { kSine, kRotate, kRamp } kind = Kind::kSine;
  int axis = 2;            // sine, rotate: 0, 1, 2 for x, y, z of the stage base frame F; ramp: also 5, rz
  double max_speed = 0;    // sine: peak speed, m/s (v(t) = max_speed sin(2 pi t / period))
  double period = 20;      // sine: seconds
  double speed_deg = 0;    // rotate: deg/s
  double speed = 0;        // ramp: m/s along x, y, z; deg/s about z
  bool has_pivot = false;  // rotate: a fixed pivot (metres, in F) set before the motion
  Eigen::Vector3d pivot = Eigen::Vector3d::Zero();

  bool rotates() const { return kind == Kind::kRotate || (kind == Kind::kRamp && axis == 5); }
  // Twist (v, w) in F, m/s and rad/s, t seconds after the motion started.
  vpColVector twistAt(double t) const;
  std::string toString() const;
};

// The sample's motion during a run: none, one term, or the sum of several ("sine:...+ramp:...").
struct SampleMotion {
  std::vector<MotionTerm> terms;  // empty: none

  bool moving() const { return !terms.empty(); }
  // The fixed pivot of the rotation term that has one (a sum may hold one pivot at most), else nullptr.
  const MotionTerm* pivotTerm() const;
  // Twist (v, w) in F, m/s and rad/s, t seconds after the motion started: the sum of the terms'.
  vpColVector twistAt(double t) const;
  std::string toString() const;  // "none", or the terms joined by '+'
  // kInvalidArgument naming the value when the stage cannot follow the motion: a speed above its speed
  // limit (each term's, and the terms' peaks summed), a sine whose peak acceleration (max_speed 2 pi /
  // period) or stroke (max_speed period / pi) is above its acceleration limit or travel along the axis, a
  // period under two frames (one command a frame). Over `duration` seconds (0: not checked): a ramp longer
  // than the axis's travel, and with `start` (the stage's pose when the motion starts) every axis the terms
  // move, their extremes summed, kept within the limits from there (rotations by their angle about the
  // axis; a pivot's translation is left to the stage's own checks).
  Status check(const StageLimits& limits, double frame_time, double duration = 0,
               const StagePose* start = nullptr) const;
};

// Bounds of parseSampleMotion, before any stage is known (SampleMotion::check then holds the motion to the
// stage's limits): no stage of the SEM moves the sample at 1 m/s or turns it at 360 deg/s, and a pivot
// farther than 1 m is outside every chamber.
constexpr double kMaxMotionSpeed = 1.0;       // m/s
constexpr double kMaxMotionSpeedDeg = 360.0;  // deg/s
constexpr double kMinMotionPeriod = 1e-3;     // s
constexpr double kMaxMotionPeriod = 1e6;      // s
constexpr double kMaxMotionPivot = 1.0;       // m, each coordinate

// "none", "sine:axis=z,max_speed=10e-6,period=20", "rotate:axis=x,speed_deg=0.2[,pivot=x;y;z]",
// "ramp:axis=x|y|z|rz,speed=V" (m/s; deg/s for rz), or a sum of terms joined by '+' (a '+' followed by a
// letter: "1e+3" stays a number): each key at most once, each number finite and within the bounds above, at
// most one pivot. Throws semvs::Error naming the spec (cut to 60 characters) and the bad key.
SampleMotion parseSampleMotion(const std::string& spec);

class MovingSampleMicroscope : public ForwardingMicroscope {
 public:
  // Sets the pivot (if the motion has one) now; the motion's time starts at the first acquire().
  MovingSampleMicroscope(Microscope& inner, Stage& stage, const SampleMotion& motion,
                         std::shared_ptr<Clock> clock);
  ~MovingSampleMicroscope() override;  // stops the stage and restores its command timeout

  // Commands the stage velocity for mid-scan, then scans. A refused stage command stops the stage and ends
  // the scan with the stage's status, kept in stageStatus() so that the autofocus reports a stage fault.
  // After a stop on request (kStopped: stop() from another thread) it commands nothing more: every
  // further acquire() answers that status.
  Status acquire(Frame* frame) override;
  // The failed stage command's status from the last acquire(); ok if its stage command succeeded.
  const Status& stageStatus() const { return stage_status_; }

  // Time since the motion started (0 before the first scan).
  double motionTime() const;

 private:
  Stage& stage_;
  SampleMotion motion_;
  std::shared_ptr<Clock> clock_;
  double t0_ = -1;
  Status stage_status_;
  double previous_timeout_ = std::numeric_limits<double>::quiet_NaN();  // the stage's, restored at the end
};

}  // namespace semvs
