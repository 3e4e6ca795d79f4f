#pragma once
// A simulated SmarPod: a 6-DoF stage with the vendor's travel, resolution, speed and acceleration limits, a
// trapezoidal velocity profile on a shared Clock, pivot-point kinematics, and fault injection for tests.
// Motion is integrated lazily: any query at clock time t first advances the state to t. docs/stage.md
// describes the behaviour in full; the short version:
//   - move(): the six pose coordinates (in the current pivot's chart, docs/frames.md) move on one straight
//     line in pose space, synchronously, with the time-optimal trapezoid that keeps every coordinate within
//     its speed and acceleration limit (x, y, z: linear limits; rx, ry, rz: angular limits, in rad).
//   - setVelocity(): the twist of the pivot point ramps to the saturated command at the acceleration limits
//     and is integrated in substeps with the exponential map; it stops at the workspace boundary.
//   - the workspace: the pose in the current pivot's chart and the pose of the platform with the pivot at
//     the origin (the physical travel) must both be inside StageLimits, so a far pivot cannot carry the
//     platform beyond its travel.
//   - commanded targets and reported poses are quantized to the resolution; platformPoseAt() is not.
//   - velocity watchdog: a velocity command not renewed within commandTimeout() ramps down to rest.
//   - every method may be called from any thread (one mutex per stage; blocking calls release it while
//     they sleep on the Clock).

#include "semvs/core/clock.hpp"
#include "semvs/devices/stage.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>
#include <visp3/core/vpMatrix.h>

#include <memory>

namespace semvs {

enum class StageFault {
  kNone,
  kTimeout,              // the next `count` commands wait fault_timeout_delay, answer kTimeout, do nothing
  kCommunicationFailed,  // the next `count` commands answer kCommunicationFailed and do nothing
  kEndstop,              // the next `count` motions stop where they are `after_s` seconds into the motion
                         // (or after injection if one is in progress); kEndstopReached is then answered
                         // by the next Status-returning call (a blocking move() answers it itself)
  kNotReferenced,        // the stage loses its reference now (as after a power cycle) and stops
  kBusy,                 // the next `count` commands answer kBusy and do nothing
};
// Every fault stops the motion: a command that is answered with a fault stops the stage where it is (a
// loop whose command was lost must not have the stage carry on with the previous velocity).
// Commands are reference(), getPose(), move(), setVelocity(), stop() and setPivot().

struct SimulatedStageOptions {
  StageLimits limits;      // travel, speeds, accelerations, resolution (SmarPod defaults)
  StagePose initial_pose;  // where the platform is at start (in the chart of `pivot`)
  bool referenced = true;  // start referenced (tests of the unreferenced path set false)
  Eigen::Vector3d pivot = Eigen::Vector3d::Zero();  // metres, in P (relative) or F (fixed)
  PivotMode pivot_mode = PivotMode::kRelative;
  double reference_duration = 2.0;   // seconds spent finding the reference marks before moving to zero
  double fault_timeout_delay = 0.5;  // seconds an injected kTimeout waits before it is answered
  // Velocity watchdog at start (Stage::setCommandTimeout): a little over a 1024 x 768 frame at scan speed
  // 3 (0.38 s). Positive; infinity disables it.
  double command_timeout = 0.5;
  double velocity_substep = 1e-3;  // seconds: integration step of velocity control
  // A stage that takes only pose targets, as the SmarPod C API: setVelocity() answers kNotSupported and
  // supportsVelocity() is false; move() (also without waiting, replacing the move in progress) works.
  bool pose_targets_only = false;
  double history_duration = 20.0;  // seconds of past motion kept for platformPoseAt(t < last update)
  void validate() const;           // throws semvs::Error naming the bad field
};

class SimulatedStage : public Stage {
 public:
  // Throws semvs::Error if the options are invalid or the initial pose is outside the workspace.
  SimulatedStage(std::shared_ptr<Clock> clock, SimulatedStageOptions options = {});

  bool isReferenced() const override;
  Status reference() override;
  Status getPose(StagePose* pose) override;
  Status move(const StagePose& target, const MoveOptions& options = {}) override;
  Status setVelocity(const vpColVector& twist, TwistFrame frame, vpColVector* applied = nullptr) override;
  Status stop() override;
  bool supportsVelocity() const override;
  Status setCommandTimeout(double seconds) override;
  double commandTimeout() const override;
  Eigen::Vector3d pivot() const override;
  PivotMode pivotMode() const override;
  // The platform does not move; the reported pose changes to the new chart. Refused with kBusy while the
  // stage moves and with kPoseUnreachable if the current pose is outside the limits in the new chart.
  Status setPivot(const Eigen::Vector3d& pivot, PivotMode mode) override;
  bool isPoseReachable(const StagePose& pose) const override;
  MoveStatus moveStatus() override;
  const StageLimits& limits() const override;

  // Ground truth for simulators and tests: FMp at clock time t, not quantized. t at or before the clock
  // advances the state to t; a later t is predicted (as if no command came before t) without committing,
  // so the SEM may sample a scan's future band times; an earlier t (down to history_duration back) is
  // interpolated from the recorded motion. Observing never changes the motion (docs/stage.md).
  vpHomogeneousMatrix platformPoseAt(double t);
  // The reported pose (quantized) at the last update, without advancing and without fault handling.
  StagePose currentPose() const;
  // FJ (see stageJacobian) at the current state (advances to the clock).
  vpMatrix jacobian(TwistFrame frame);

  void injectFault(StageFault fault, int count = 1, double after_s = 0.0);
  // Number of commands that would have crossed a limit and were saturated or refused: moves and pivot
  // changes refused as unreachable, velocity commands saturated to the speed limits, and velocity motions
  // stopped at the workspace boundary (a safety counter for tests and reports).
  int limitInterventions() const;
  // Number of velocity commands that expired up to now (the watchdog stopped the stage).
  int watchdogStops();

 private:
  struct State;
  std::shared_ptr<Clock> clock_;
  std::shared_ptr<State> state_;
};

}  // namespace semvs
