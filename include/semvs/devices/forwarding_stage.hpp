#pragma once
// A Stage that forwards every call to another one: decorators derive from it and override only the calls
// they change (a checker of every command, a recorder, a link that dies in a test), so that a call added to
// Stage, such as supportsVelocity(), is forwarded in one place.

#include "semvs/devices/stage.hpp"

namespace semvs {

class ForwardingStage : public Stage {
 public:
  explicit ForwardingStage(Stage& inner) : inner_(inner) {}
  ForwardingStage(const ForwardingStage&) = delete;
  ForwardingStage& operator=(const ForwardingStage&) = delete;
  bool isReferenced() const override { return inner_.isReferenced(); }
  Status reference() override { return inner_.reference(); }
  Status getPose(StagePose* pose) override { return inner_.getPose(pose); }
  Status move(const StagePose& target, const MoveOptions& options = {}) override {
    return inner_.move(target, options);
  }
  Status setVelocity(const vpColVector& twist, TwistFrame frame, vpColVector* applied = nullptr) override {
    return inner_.setVelocity(twist, frame, applied);
  }
  Status stop() override { return inner_.stop(); }
  bool supportsVelocity() const override { return inner_.supportsVelocity(); }
  Status setCommandTimeout(double s) override { return inner_.setCommandTimeout(s); }
  double commandTimeout() const override { return inner_.commandTimeout(); }
  Eigen::Vector3d pivot() const override { return inner_.pivot(); }
  PivotMode pivotMode() const override { return inner_.pivotMode(); }
  Status setPivot(const Eigen::Vector3d& c, PivotMode mode) override { return inner_.setPivot(c, mode); }
  bool isPoseReachable(const StagePose& pose) const override { return inner_.isPoseReachable(pose); }
  MoveStatus moveStatus() override { return inner_.moveStatus(); }
  const StageLimits& limits() const override { return inner_.limits(); }

 protected:
  Stage& inner_;
};

}  // namespace semvs
