#pragma once
// What semvs needs from a positioning stage, shaped after the SmarPod API (a 6-DoF parallel-kinematics
// stage). A lab implements this for its stage; devices/sim/simulated_stage.hpp is the simulated SmarPod.
//
// Frames: F is the stage's fixed base frame, P its moving platform (the sample holder). A pose is FMp in
// the SmarPod convention (StagePose: metres, degrees, R = Rz Ry Rx), with rotations about the pivot point:
//   FMp = T(c + t) R T(-c),  t = (x, y, z),  c the pivot point (in P for a relative pivot, in F for a
// fixed one; the two agree at pose zero).
// Every command passes the reachability check before anything is sent; no command may take the stage out
// of its limits. Methods return a Status (never throw) so that a real-time loop can react.
//
// Threads: one thread (the loop) commands the stage. The queries getPose(), moveStatus(), isReferenced(),
// pivot(), pivotMode(), isPoseReachable(), limits() and commandTimeout(), and the command stop(), may come
// from other threads at any time (a GUI polling the pose, an emergency stop), also while a command blocks.
// A stop() from another thread cancels the loop's motion: its blocking call, else its next motion command,
// answers kStopped (docs/stage.md, "Threads"); the loops then end with that reason.
// Velocity watchdog: a velocity command that is not renewed within commandTimeout() stops the stage, so a
// loop that blocks (a frame that does not come) cannot leave it moving. docs/stage.md has the contract.

#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"

#include <visp3/core/vpColVector.h>

#include <Eigen/Core>

namespace semvs {

struct StageLimits {
  StagePose min{-6e-3, -6e-3, -3e-3, -8, -8, -15};
  StagePose max{6e-3, 6e-3, 3e-3, 8, 8, 15};
  double max_linear_speed = 1e-3;                  // m/s
  double max_angular_speed = 0.17453292519943295;  // rad/s (10 deg/s)
  double max_linear_acceleration = 1e-2;           // m/s^2
  double max_angular_acceleration = 1.745;         // rad/s^2
  double linear_resolution = 1e-9;                 // m
  double angular_resolution = 1e-6;                // rad

  bool contains(const StagePose& p) const;
  // kOk, or kPoseUnreachable naming the first coordinate outside and its range.
  Status check(const StagePose& p) const;
};

enum class MoveStatus { kStopped, kMoving, kHolding, kVelocityControl, kReferencing };
enum class PivotMode { kRelative, kFixed };  // relative: moves with the platform; fixed: fixed in F
enum class TwistFrame { kBase, kPlatform };  // frame in which a velocity command is expressed

struct MoveOptions {
  bool wait = true;      // block until the target is reached (on the stage's Clock)
  double hold_time = 0;  // seconds to actively hold the target afterwards (0: none, infinite: < 0)
};

// FMp of a pose in the chart of pivot c: T(c + t) R T(-c) (docs/frames.md), and its inverse.
vpHomogeneousMatrix platformFromPose(const StagePose& pose, const Eigen::Vector3d& pivot);
StagePose poseFromPlatform(const vpHomogeneousMatrix& FMp, const Eigen::Vector3d& pivot);
// Where the pivot point is in F: c + t for a relative pivot (it rides with the platform), c for a fixed one.
Eigen::Vector3d pivotInBase(const StagePose& pose, const Eigen::Vector3d& pivot, PivotMode mode);

// Stage Jacobian FJ: maps a velocity command (v, w) about the pivot, expressed in `frame`, to the twist of
// the platform at F's origin expressed in F (the twist that cV_F carries to the SEM frame, so the
// eye-to-hand Jacobian is J = -L cV_F FJ, docs/physics.md). With q the pivot point in F and R = FRp:
//   FJ = [I [q]x; 0 I] * (kBase ? I : diag(R, R)).
// FJ is always invertible: command = FJ^-1 * desired twist.
Eigen::Matrix<double, 6, 6> stageJacobian(const Eigen::Vector3d& pivot_in_base, const Eigen::Matrix3d& FRp,
                                          TwistFrame frame);

// The command timeout for a loop that renews its velocity command every `period` seconds (a frame time):
// max(1.5 period, period + 0.1 s), so that the loop's own jitter never trips the watchdog.
double commandTimeoutForPeriod(double period);

// A device is one piece of hardware: it cannot be copied (a copy would be a second handle on the same
// controller); it is shared by reference or by pointer.
class Stage {
 public:
  Stage() = default;
  Stage(const Stage&) = delete;
  Stage& operator=(const Stage&) = delete;
  virtual ~Stage() = default;

  virtual bool isReferenced() const = 0;
  virtual Status reference() = 0;

  virtual Status getPose(StagePose* pose) = 0;
  // Refused with kPoseUnreachable (and nothing moves) when the target is outside the limits or not
  // reachable from here with the current pivot.
  virtual Status move(const StagePose& target, const MoveOptions& options = {}) = 0;
  // Twist (v, w) in m/s and rad/s of the pivot point and the platform, expressed in `frame`. Saturated to
  // the speed limits (the applied twist is written to `applied` if not null); the motion stops at the
  // workspace boundary instead of crossing it. A velocity command lasts until the next command, stop(), or
  // until it expires: commandTimeout() seconds after it was given unless another setVelocity() renews it.
  virtual Status setVelocity(const vpColVector& twist, TwistFrame frame, vpColVector* applied = nullptr) = 0;
  virtual Status stop() = 0;

  // Capability: false for a stage that takes only pose targets (the SmarPod C API moves to a target with
  // Smarpod_Move, without waiting, at the speed of Smarpod_SetSpeed, and has no velocity call). Such a
  // stage answers setVelocity() with kNotSupported; a loop streams targets to move() with wait = false.
  virtual bool supportsVelocity() const { return true; }

  // Velocity watchdog. A velocity command not renewed within `seconds` stops the stage, decelerating at its
  // maximum accelerations; moveStatus() then reports kStopped. Moves and referencing are not affected.
  // seconds > 0 (infinity: no watchdog), else kInvalidArgument; it applies to the command in progress too
  // (counted from when that was given). The base class has no watchdog: it answers kNotSupported and
  // commandTimeout() is infinite; a stage that has one overrides both (decorators forward them).
  virtual Status setCommandTimeout(double seconds);
  virtual double commandTimeout() const;

  virtual Eigen::Vector3d pivot() const = 0;  // metres, in F (fixed) or P (relative)
  virtual PivotMode pivotMode() const = 0;
  virtual Status setPivot(const Eigen::Vector3d& pivot, PivotMode mode) = 0;

  virtual bool isPoseReachable(const StagePose& pose) const = 0;
  virtual MoveStatus moveStatus() = 0;
  virtual const StageLimits& limits() const = 0;
};

// A starting point for a lab's stage: what a stage may not have answers kNotSupported (the capability
// query: a loop that needs the feature stops with that status), so a driver implements only getPose(),
// stop(), moveStatus() and limits(), then what its hardware does. Defaults: always referenced (absolute
// encoders) and reference() not supported; no move(), no setVelocity(); the pivot fixed at the platform
// origin (relative) and setPivot() not supported; reachable = inside limits(); no watchdog (Stage's).
class StageBase : public Stage {
 public:
  bool isReferenced() const override { return true; }
  Status reference() override;
  Status move(const StagePose& target, const MoveOptions& options = {}) override;
  Status setVelocity(const vpColVector& twist, TwistFrame frame, vpColVector* applied = nullptr) override;
  Eigen::Vector3d pivot() const override { return Eigen::Vector3d::Zero(); }
  PivotMode pivotMode() const override { return PivotMode::kRelative; }
  Status setPivot(const Eigen::Vector3d& pivot, PivotMode mode) override;
  bool isPoseReachable(const StagePose& pose) const override { return limits().contains(pose); }
};

}  // namespace semvs
