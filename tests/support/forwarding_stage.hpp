#pragma once
// A Stage that forwards every call to another one: tests derive from it and override only the calls they
// watch or break (a recorder of commands, a link that dies mid-run).

#include "semvs/devices/stage.hpp"

namespace semvs::test {

class ForwardingStage : public Stage {
 public:
  explicit ForwardingStage(Stage& inner) : inner_(inner) {}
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

}  // namespace semvs::test
