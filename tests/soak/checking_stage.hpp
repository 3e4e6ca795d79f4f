#pragma once
// A Stage decorator for the soak: forwards every call to the stage under test and checks what the algorithm
// sends and where the stage gets to. Every command (move target, velocity twist) is checked for non-finite
// values and against the limits; after every call (and whenever the harness asks, e.g. after each frame)
// the stage's true pose is checked against the travel. Each override is one line through watch(), so a
// method added to Stage costs one line here.

#include "semvs/core/pose.hpp"
#include "semvs/devices/forwarding_stage.hpp"

#include <cmath>
#include <functional>
#include <string>
#include <vector>

namespace semvs::test {

struct StageCheckCounts {
  int commands = 0;
  int nan_commands = 0;            // a move target or twist with a NaN or infinite entry
  int command_violations = 0;      // a move target outside the limits, or a twist above the speed limits
  int pose_violations = 0;         // a reached pose outside the limits (beyond one resolution step)
  std::vector<std::string> notes;  // the first few violations, for the report
};

class CheckingStage : public ForwardingStage {
 public:
  // `true_pose` gives the stage's pose now, without going through the Stage interface (ground truth: the
  // simulator's, so that checking injects no command and consumes no fault).
  CheckingStage(Stage& inner, std::function<StagePose()> true_pose)
      : ForwardingStage(inner), true_pose_(std::move(true_pose)) {}

  Status reference() override { return watch(inner_.reference()); }
  Status getPose(StagePose* pose) override { return watch(inner_.getPose(pose)); }
  Status move(const StagePose& target, const MoveOptions& options = {}) override {
    return watch((checkTarget(target), inner_.move(target, options)));
  }
  Status setVelocity(const vpColVector& twist, TwistFrame frame, vpColVector* applied = nullptr) override {
    return watch((checkTwist(twist), inner_.setVelocity(twist, frame, applied)));
  }
  Status stop() override { return watch(inner_.stop()); }
  Status setPivot(const Eigen::Vector3d& p, PivotMode mode) override {
    return watch(inner_.setPivot(p, mode));
  }
  MoveStatus moveStatus() override { return watch(inner_.moveStatus()); }
  Status setCommandTimeout(double seconds) override { return watch(inner_.setCommandTimeout(seconds)); }

  // Checks the true pose now (the harness calls it after every frame too).
  void checkPose() {
    const StagePose p = true_pose_();
    const StageLimits& l = inner_.limits();
    const double lin = 2 * l.linear_resolution, ang = rad2deg(2 * l.angular_resolution);
    StageLimits wide = l;
    wide.min = {l.min.x - lin,      l.min.y - lin,      l.min.z - lin,
                l.min.rx_deg - ang, l.min.ry_deg - ang, l.min.rz_deg - ang};
    wide.max = {l.max.x + lin,      l.max.y + lin,      l.max.z + lin,
                l.max.rx_deg + ang, l.max.ry_deg + ang, l.max.rz_deg + ang};
    if (!wide.contains(p)) note(&counts.pose_violations, "pose " + p.toString() + " outside the limits");
  }

  StageCheckCounts counts;

 private:
  template <typename T>
  T watch(T result) {
    checkPose();
    return result;
  }
  void note(int* counter, const std::string& what) {
    ++*counter;
    if (counts.notes.size() < 5) counts.notes.push_back(what);
  }
  void checkTarget(const StagePose& t) {
    ++counts.commands;
    const double v[6] = {t.x, t.y, t.z, t.rx_deg, t.ry_deg, t.rz_deg};
    for (double x : v)
      if (!std::isfinite(x)) return note(&counts.nan_commands, "move to " + t.toString());
    if (!inner_.limits().contains(t)) note(&counts.command_violations, "move to " + t.toString());
  }
  void checkTwist(const vpColVector& w) {
    ++counts.commands;
    if (w.size() != 6) return note(&counts.command_violations, "twist of size " + std::to_string(w.size()));
    for (unsigned i = 0; i < 6; ++i)
      if (!std::isfinite(w[i])) return note(&counts.nan_commands, "non-finite twist");
    const StageLimits& l = inner_.limits();
    const double v = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    const double a = std::sqrt(w[3] * w[3] + w[4] * w[4] + w[5] * w[5]);
    if (v > l.max_linear_speed * (1 + 1e-9) || a > l.max_angular_speed * (1 + 1e-9))
      note(&counts.command_violations, "twist above the speed limits");
  }

  std::function<StagePose()> true_pose_;
};

}  // namespace semvs::test
