#include "semvs/devices/sim/simulated_stage.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <deque>
#include <limits>
#include <mutex>
#include <string>
#include <thread>

namespace semvs {
namespace {

using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;

// FMp as rotation and translation (the platform's origin in F).
struct Rigid {
  Mat3 R = Mat3::Identity();
  Vec3 p = Vec3::Zero();
};

Mat3 skew(const Vec3& a) {
  Mat3 S;
  S << 0, -a.z(), a.y(), a.z(), 0, -a.x(), -a.y(), a.x(), 0;
  return S;
}

// exp of the se(3) element (rho, phi) (translation part, rotation vector), as (R, V rho). Series near zero
// so that 1 ms substeps at micro-radian rates keep full precision.
Rigid expSE3(const Vec3& rho, const Vec3& phi) {
  const double th = phi.norm();
  const Mat3 W = skew(phi), W2 = W * W;
  double a, b, c;  // sin(th)/th, (1 - cos th)/th^2, (th - sin th)/th^3
  if (th < 1e-4) {
    const double t2 = th * th;
    a = 1 - t2 / 6 + t2 * t2 / 120;
    b = 0.5 - t2 / 24 + t2 * t2 / 720;
    c = 1.0 / 6 - t2 / 120 + t2 * t2 / 5040;
  } else {
    a = std::sin(th) / th;
    b = (1 - std::cos(th)) / (th * th);
    c = (th - std::sin(th)) / (th * th * th);
  }
  Rigid M;
  M.R = Mat3::Identity() + a * W + b * W2;
  M.p = (Mat3::Identity() + b * W + c * W2) * rho;
  return M;
}

Rigid compose(const Rigid& A, const Rigid& B) {
  return {A.R * B.R, A.R * B.p + A.p};
}

// Pose coordinates in SI (x, y, z in m; rx, ry, rz in rad), the chart used for interpolation.
using Coords = std::array<double, 6>;

Coords coordsFromPose(const StagePose& s) {
  return {s.x, s.y, s.z, deg2rad(s.rx_deg), deg2rad(s.ry_deg), deg2rad(s.rz_deg)};
}
StagePose poseFromCoords(const Coords& q) {
  return {q[0], q[1], q[2], rad2deg(q[3]), rad2deg(q[4]), rad2deg(q[5])};
}

// FMp = T(c + t) R T(-c): p = c + t - R c.
Rigid rigidFromCoords(const Coords& q, const Vec3& c) {
  Rigid M;
  M.R = rotationFromXyzFixed(q[3], q[4], q[5]);
  M.p = c + Vec3(q[0], q[1], q[2]) - M.R * c;
  return M;
}
Coords coordsFromRigid(const Rigid& M, const Vec3& c) {
  const Vec3 t = M.p - c + M.R * c;
  const Vec3 r = xyzFixedFromRotation(M.R);
  return {t.x(), t.y(), t.z(), r.x(), r.y(), r.z()};
}

vpHomogeneousMatrix vispFromRigid(const Rigid& M) {
  Eigen::Matrix4d E = Eigen::Matrix4d::Identity();
  E.topLeftCorner<3, 3>() = M.R;
  E.topRightCorner<3, 1>() = M.p;
  return toVisp(E);
}

// Rounds to the resolution (angles in radians), then keeps the result inside the limits: rounding a pose
// that is inside must not report one that is outside.
StagePose quantize(const StagePose& pose, const StageLimits& l) {
  auto a = pose.toArray();
  const auto lo = l.min.toArray(), hi = l.max.toArray();
  for (int i = 0; i < 6; ++i) {
    if (i < 3) {
      a[i] = std::round(a[i] / l.linear_resolution) * l.linear_resolution;
    } else {
      a[i] = rad2deg(std::round(deg2rad(a[i]) / l.angular_resolution) * l.angular_resolution);
    }
    a[i] = std::min(hi[i], std::max(lo[i], a[i]));
  }
  return StagePose::fromArray(a);
}

// Normalized trapezoid on the path parameter s in [0, 1]: accelerate at A for ta, cruise at vpk for tc,
// decelerate for ta.
struct Profile {
  double A = 0, vpk = 0, ta = 0, tc = 0, T = 0;

  static Profile make(double V, double A) {
    Profile p;
    p.A = A;
    if (V * V / A >= 1.0) {  // never reaches V: triangle
      p.ta = std::sqrt(1.0 / A);
      p.vpk = A * p.ta;
      p.tc = 0;
    } else {
      p.ta = V / A;
      p.vpk = V;
      p.tc = 1.0 / V - V / A;
    }
    p.T = 2 * p.ta + p.tc;
    return p;
  }
  double s(double tau) const {
    if (tau <= 0) return 0;
    if (tau >= T) return 1;
    if (tau < ta) return 0.5 * A * tau * tau;
    if (tau < ta + tc) return 0.5 * A * ta * ta + vpk * (tau - ta);
    const double r = T - tau;
    return 1 - 0.5 * A * r * r;
  }
};

bool isMotion(MoveStatus m) {
  return m == MoveStatus::kMoving || m == MoveStatus::kVelocityControl || m == MoveStatus::kReferencing;
}

bool allFinite(const vpColVector& v) {
  for (unsigned i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i])) return false;
  return true;
}

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

using Lock = std::unique_lock<std::mutex>;

// A blocking call sleeps on the Clock without the stage's mutex, so that other threads can poll meanwhile.
void sleepUnlocked(Lock& lock, Clock& clock, double dt) {
  lock.unlock();
  clock.sleepFor(dt);
  lock.lock();
}

}  // namespace

void SimulatedStageOptions::validate() const {
  const auto lo = limits.min.toArray(), hi = limits.max.toArray();
  static const char* names[] = {"x", "y", "z", "rx", "ry", "rz"};
  for (int i = 0; i < 6; ++i) {
    // Pose zero must be reachable: reference() goes there.
    if (!std::isfinite(lo[i]) || !std::isfinite(hi[i]) || lo[i] > 0 || hi[i] < 0 || lo[i] >= hi[i])
      throw Error(std::string("SimulatedStageOptions.limits: ") + names[i] +
                  " range must be finite, increasing and contain 0");
  }
  if (limits.max.rx_deg > 89 || limits.max.ry_deg > 89 || limits.min.rx_deg < -89 ||
      limits.min.ry_deg < -89 || limits.max.rz_deg > 179 || limits.min.rz_deg < -179)
    throw Error(
        "SimulatedStageOptions.limits: rotations must stay inside the chart (|rx|, |ry| < 89 deg, |rz| < 179 "
        "deg)");
  const std::pair<const char*, double> positive[] = {
      {"limits.max_linear_speed", limits.max_linear_speed},
      {"limits.max_angular_speed", limits.max_angular_speed},
      {"limits.max_linear_acceleration", limits.max_linear_acceleration},
      {"limits.max_angular_acceleration", limits.max_angular_acceleration},
      {"limits.linear_resolution", limits.linear_resolution},
      {"limits.angular_resolution", limits.angular_resolution},
      {"velocity_substep", velocity_substep}};
  for (const auto& [name, value] : positive)
    if (!(std::isfinite(value) && value > 0))
      throw Error(std::string("SimulatedStageOptions.") + name + " must be positive and finite");
  if (velocity_substep > 0.1) throw Error("SimulatedStageOptions.velocity_substep must be at most 0.1 s");
  const std::pair<const char*, double> non_negative[] = {{"reference_duration", reference_duration},
                                                         {"fault_timeout_delay", fault_timeout_delay},
                                                         {"history_duration", history_duration}};
  for (const auto& [name, value] : non_negative)
    if (!(std::isfinite(value) && value >= 0))
      throw Error(std::string("SimulatedStageOptions.") + name + " must be non-negative and finite");
  if (!(command_timeout > 0))
    throw Error("SimulatedStageOptions.command_timeout must be positive (infinity: no watchdog)");
  if (!pivot.allFinite()) throw Error("SimulatedStageOptions.pivot must be finite");
  for (double a : initial_pose.toArray())
    if (!std::isfinite(a)) throw Error("SimulatedStageOptions.initial_pose must be finite");
}

struct SimulatedStage::State {
  std::mutex mutex;           // every public method holds it (blocking ones release it while they sleep)
  SimulatedStageOptions opt;  // constant after construction
  double command_timeout = 0.5;
  bool referenced = true;
  int interventions = 0;

  enum class CommandFault { kNone, kTimeout, kCommunicationFailed, kBusy };
  CommandFault command_fault = CommandFault::kNone;
  int command_fault_count = 0;

  // A stop() from another thread than the commanding loop's (docs/stage.md, "Threads"): the loop's blocking
  // call answers kStopped, else its next motion command does (and is not sent).
  std::thread::id commander;  // the thread of the last motion command (move, setVelocity, reference)
  bool session = false;       // the commander gave a motion command and has not called stop() since
  unsigned remote_stops = 0;  // stops from another thread during a session
  bool cancel_pending = false;

  // A motion command from the commander answers a stop not yet reported; a new thread starts afresh.
  Status claimCommand() {
    const std::thread::id self = std::this_thread::get_id();
    if (self != commander) {
      commander = self;
      cancel_pending = false;
    } else if (cancel_pending) {
      cancel_pending = false;
      return Status(StatusCode::kStopped,
                    "stopped by request: stop() came from another thread; this command was not sent");
    }
    session = true;
    return Status::ok();
  }
  void noteStop() {
    if (std::this_thread::get_id() == commander) {
      session = false;  // the loop stops itself: it has ended, nothing is left to tell it
      cancel_pending = false;
      return;
    }
    if (!session) return;  // no loop to tell: the stop only stops
    ++remote_stops;
    cancel_pending = true;
  }
  // After a blocking wait that began with `stops_before`: kStopped if a stop from another thread came.
  Status cancelledWhileWaiting(unsigned stops_before, const char* what) {
    if (remote_stops == stops_before) return Status::ok();
    cancel_pending = false;  // reported here
    return Status(StatusCode::kStopped,
                  std::string("stopped by request: stop() came from another thread during the ") + what);
  }

  // Everything that evolves with time, copyable so that platformPoseAt() can predict ahead of the clock.
  struct Dynamics {
    double time = 0;
    Rigid M;
    Vec3 pivot = Vec3::Zero();
    PivotMode pivot_mode = PivotMode::kRelative;
    MoveStatus mode = MoveStatus::kStopped;
    // move() and reference(): straight line q0 -> q1 in pose coordinates, s(t - t0).
    Coords q0{}, q1{};
    double t0 = 0;
    Profile profile;
    double hold_time = 0;  // after a move: 0 none, < 0 forever
    double hold_until = 0;
    // setVelocity(): current and commanded twist (v, w) of the pivot point, in `frame`.
    TwistFrame frame = TwistFrame::kBase;
    Vec3 v = Vec3::Zero(), w = Vec3::Zero(), v_cmd = Vec3::Zero(), w_cmd = Vec3::Zero();
    double cmd_time = 0;  // when the velocity command was given (the watchdog counts from there)
    int watchdog_stops = 0;
    // Endstop fault: motions still to stop, delay, deadline of the motion in progress (NaN: not armed).
    int endstop_pending = 0;
    double endstop_after = 0;
    double endstop_deadline = kNaN;
    bool endstop_latched = false;
    int boundary_stops = 0;
  };
  Dynamics dyn;   // committed: changed only by commands and whole substeps
  Dynamics view;  // what the last observation saw (dyn previewed to the observed time)
  std::deque<std::pair<double, Rigid>> history;

  // --- workspace ---------------------------------------------------------------------------------
  Status workspaceCheck(const StagePose& pose, const Vec3& c) const {
    Status s = opt.limits.check(pose);
    if (!s) return s;
    if (c.isZero(0)) return s;
    // The physical travel: the same platform pose seen with the pivot at the origin.
    const StagePose physical =
        poseFromCoords(coordsFromRigid(rigidFromCoords(coordsFromPose(pose), c), Vec3::Zero()));
    s = opt.limits.check(physical);
    if (!s)
      return Status(StatusCode::kPoseUnreachable, "platform travel (pose about the origin): " + s.message());
    return s;
  }
  bool inside(const Rigid& M, const Dynamics& d) const {
    const StagePose pose = poseFromCoords(coordsFromRigid(M, d.pivot));
    return workspaceCheck(pose, d.pivot).isOk();
  }

  // --- time integration --------------------------------------------------------------------------
  static void stopMotion(Dynamics& d) {
    d.mode = MoveStatus::kStopped;
    d.v = d.w = d.v_cmd = d.w_cmd = Vec3::Zero();
    d.endstop_deadline = kNaN;  // the fault stays pending for the next motion
  }
  static void beginMotion(Dynamics& d) {
    if (d.endstop_pending > 0 && std::isnan(d.endstop_deadline))
      d.endstop_deadline = d.time + d.endstop_after;
  }
  static void hitEndstop(Dynamics& d) {
    stopMotion(d);
    --d.endstop_pending;
    d.endstop_latched = true;
  }

  // One substep of velocity control of length h with the (average) twist (v, w) in d.frame.
  static Rigid stepVelocity(const Dynamics& d, Vec3 v, Vec3 w, double h) {
    const Rigid& M = d.M;
    const Vec3& c = d.pivot;
    if (d.pivot_mode == PivotMode::kRelative) {
      if (d.frame == TwistFrame::kBase) {
        // The pivot (platform point c) moves with v, the platform turns with w about it: exact for a constant
        // twist (the pivot goes straight, the rotation is one exponential).
        const Vec3 q = M.R * c + M.p + v * h;
        Rigid out;
        out.R = expSE3(Vec3::Zero(), w * h).R * M.R;
        out.p = q - out.R * c;
        return out;
      }
      // Constant body twist at P's origin: (v - w x c, w), applied on the right.
      return compose(M, expSE3((v - w.cross(c)) * h, w * h));
    }
    if (d.frame == TwistFrame::kPlatform) {
      // The axes turn during the substep: take them at its middle (second order).
      const Mat3 R_mid = M.R * expSE3(Vec3::Zero(), 0.5 * h * w).R;
      v = R_mid * v;
      w = R_mid * w;
    }
    // Fixed pivot: constant spatial twist at F's origin (v - w x c, w), applied on the left.
    return compose(expSE3((v - w.cross(c)) * h, w * h), M);
  }

  // Twist after ramping for h towards the command at the acceleration limit (vector-wise, so the direction
  // of the change is kept).
  static Vec3 ramp(const Vec3& cur, const Vec3& cmd, double a, double h) {
    const Vec3 delta = cmd - cur;
    const double n = delta.norm();
    if (n <= a * h) return cmd;
    return cur + delta * (a * h / n);
  }

  void record(const Dynamics& d) {
    if (history.size() >= 2) {
      // At rest, stretch the last interval instead of piling up identical entries.
      auto& last = history.back();
      const auto& prev = history[history.size() - 2];
      if (last.second.p == d.M.p && last.second.R == d.M.R && prev.second.p == d.M.p &&
          prev.second.R == d.M.R) {
        last.first = d.time;
        return;
      }
    }
    history.emplace_back(d.time, d.M);
    while (history.size() > 2 && history[1].first < d.time - opt.history_duration) history.pop_front();
  }

  // Advances d to time t. Substeps never cross a ramp end, an endstop deadline or the end of a move, so
  // that each piece has a linearly varying (or constant) twist. With split = false, velocity control stops
  // at the last whole substep before t: substep boundaries then depend only on the commands, not on when
  // the motion is observed, and observe() previews the rest.
  void advance(Dynamics& d, double t, bool commit, bool split = true) {
    const StageLimits& l = opt.limits;
    while (d.time < t) {
      switch (d.mode) {
        case MoveStatus::kStopped:
          d.time = t;
          break;
        case MoveStatus::kHolding:
          if (d.hold_time >= 0 && d.hold_until <= t) {
            d.time = std::max(d.time, d.hold_until);
            d.mode = MoveStatus::kStopped;
          } else {
            d.time = t;
          }
          break;
        case MoveStatus::kMoving:
        case MoveStatus::kReferencing: {
          const double end = d.t0 + d.profile.T;
          double next = std::min({t, end, d.time + opt.velocity_substep});
          const bool endstop = !std::isnan(d.endstop_deadline) && d.endstop_deadline <= next;
          if (endstop) next = std::max(d.time, d.endstop_deadline);
          d.time = next;
          const double s = d.profile.s(d.time - d.t0);
          Coords q;
          for (int i = 0; i < 6; ++i) q[i] = d.q0[i] + s * (d.q1[i] - d.q0[i]);
          d.M = rigidFromCoords(q, d.pivot);
          if (endstop) {
            hitEndstop(d);
          } else if (d.time >= end) {
            d.M = rigidFromCoords(d.q1, d.pivot);
            const bool hold = d.mode == MoveStatus::kMoving && d.hold_time != 0;
            stopMotion(d);
            if (hold) {
              d.mode = MoveStatus::kHolding;
              d.hold_until = end + d.hold_time;
            }
          }
          break;
        }
        case MoveStatus::kVelocityControl: {
          const double expiry = d.cmd_time + command_timeout;
          if (d.time >= expiry && !(d.v_cmd.isZero(0) && d.w_cmd.isZero(0))) {
            // The watchdog: the command was not renewed in time, ramp down to rest.
            d.v_cmd = d.w_cmd = Vec3::Zero();
            ++d.watchdog_stops;
          }
          // A ramp that is done but for rounding is done: no substeps of 1e-20 s.
          if ((d.v_cmd - d.v).norm() <= l.max_linear_acceleration * 1e-12) d.v = d.v_cmd;
          if ((d.w_cmd - d.w).norm() <= l.max_angular_acceleration * 1e-12) d.w = d.w_cmd;
          double h = opt.velocity_substep;
          const double dv = (d.v_cmd - d.v).norm(), dw = (d.w_cmd - d.w).norm();
          if (dv > 0) h = std::min(h, dv / l.max_linear_acceleration);
          if (dw > 0) h = std::min(h, dw / l.max_angular_acceleration);
          bool endstop = false;
          if (!std::isnan(d.endstop_deadline) && d.endstop_deadline <= d.time + h) {
            h = std::max(0.0, d.endstop_deadline - d.time);
            endstop = true;
          }
          // The expiry is a substep boundary, so that it does not depend on when the stage is observed.
          bool expires = false;
          if (expiry > d.time && d.time + h >= expiry && (!endstop || expiry < d.endstop_deadline)) {
            h = expiry - d.time;
            expires = true;
            endstop = false;
          }
          if (d.time + h > t) {  // then the deadlines, if any, are after t too
            if (!split) return;
            h = t - d.time;
            endstop = false;
            expires = false;
          }
          auto piece = [&](double hh, Vec3* v1, Vec3* w1) {
            *v1 = ramp(d.v, d.v_cmd, l.max_linear_acceleration, hh);
            *w1 = ramp(d.w, d.w_cmd, l.max_angular_acceleration, hh);
            return stepVelocity(d, 0.5 * (d.v + *v1), 0.5 * (d.w + *w1), hh);
          };
          Vec3 v1, w1;
          Rigid M1 = piece(h, &v1, &w1);
          if (!inside(M1, d)) {
            // Stop at the boundary: the longest part of the substep that stays inside.
            double lo = 0, hi = h;
            for (int it = 0; it < 60 && hi - lo > 1e-12; ++it) {
              const double mid = 0.5 * (lo + hi);
              Vec3 vm, wm;
              (inside(piece(mid, &vm, &wm), d) ? lo : hi) = mid;
            }
            d.M = piece(lo, &v1, &w1);
            d.time += lo;  // at rest from here on (the next pass of the loop)
            stopMotion(d);
            ++d.boundary_stops;
            break;
          }
          d.M = M1;
          d.v = v1;
          d.w = w1;
          if (expires)
            d.time = std::min(expiry, t);  // exactly: the next pass must see the command expired
          else
            d.time = (h >= t - d.time) ? t : d.time + h;
          if (endstop) {
            hitEndstop(d);
          } else if (d.v.isZero(0) && d.w.isZero(0) && d.v_cmd.isZero(0) && d.w_cmd.isZero(0)) {
            stopMotion(d);
          }
          break;
        }
      }
      if (commit) record(d);
    }
  }

  // Brings the state to t for reading: commits whole substeps only, so that observing the stage does not
  // change its motion (not even by rounding), and previews the rest. Events up to t (ramp ends, endstops)
  // are on substep boundaries and so committed; a boundary stop found in the preview is committed too.
  const Dynamics& observe(double t) {
    advance(dyn, t, true, false);
    view = dyn;
    if (view.time < t) {
      advance(view, t, false, true);
      if (view.boundary_stops != dyn.boundary_stops) {
        dyn = view;
        record(dyn);
      }
    }
    return view;
  }
  // Brings the committed state exactly to t: a command changes the motion at t.
  void commitTo(double t) {
    advance(dyn, t, true, true);
    view = dyn;
  }

  // A command goes through the link first (injected timeout, communication failure, busy), then the
  // latched endstop error is reported, then the reference is checked (for motions).
  // A query (getPose) only observes; other commands commit the state to the clock's time.
  Status preamble(Lock& lock, Clock& clock, bool motion, bool query = false) {
    if (query)
      observe(clock.now());
    else
      commitTo(clock.now());
    if (command_fault != CommandFault::kNone && command_fault_count > 0) {
      const CommandFault f = command_fault;
      if (--command_fault_count == 0) command_fault = CommandFault::kNone;
      commitTo(clock.now());
      stopMotion(dyn);
      view = dyn;
      if (f == CommandFault::kTimeout) {
        sleepUnlocked(lock, clock, opt.fault_timeout_delay);
        commitTo(clock.now());
        char buf[120];
        std::snprintf(buf, sizeof buf, "stage did not answer within %.3g s (injected)",
                      opt.fault_timeout_delay);
        return Status(StatusCode::kTimeout, buf);
      }
      if (f == CommandFault::kCommunicationFailed)
        return Status(StatusCode::kCommunicationFailed, "link to the stage failed (injected)");
      return Status(StatusCode::kBusy, "stage is busy (injected)");
    }
    if (dyn.endstop_latched) {
      dyn.endstop_latched = false;
      return Status(StatusCode::kEndstopReached, "a positioner reached an end stop; the stage stopped");
    }
    if (motion && !referenced)
      return Status(StatusCode::kNotReferenced, "stage is not referenced: call reference() first");
    return Status::ok();
  }

  // Plans a straight line in pose coordinates from here to q1, starting at t0: the path speed is limited
  // by the coordinate that is slowest for its share of the distance, in speed and in acceleration.
  void planLine(const Coords& q1, double t0) {
    const StageLimits& l = opt.limits;
    dyn.q0 = coordsFromRigid(dyn.M, dyn.pivot);
    dyn.q1 = q1;
    double V = std::numeric_limits<double>::infinity(), A = V;
    for (int i = 0; i < 6; ++i) {
      const double dist = std::abs(dyn.q1[i] - dyn.q0[i]);
      if (dist == 0) continue;
      V = std::min(V, (i < 3 ? l.max_linear_speed : l.max_angular_speed) / dist);
      A = std::min(A, (i < 3 ? l.max_linear_acceleration : l.max_angular_acceleration) / dist);
    }
    dyn.profile = std::isinf(V) ? Profile{} : Profile::make(V, A);
    dyn.t0 = t0;
  }
  // A new motion replaces the current one; an endstop armed on a motion in progress stays armed.
  static void replaceMotion(Dynamics& d, MoveStatus mode) {
    const bool was_moving = isMotion(d.mode);
    const double deadline = d.endstop_deadline;
    stopMotion(d);
    d.mode = mode;
    if (was_moving) d.endstop_deadline = deadline;
    beginMotion(d);
  }
  // Blocks on the clock until the line ends, or until an armed endstop stops it earlier.
  void waitForMotion(Lock& lock, Clock& clock) {
    double until = dyn.t0 + dyn.profile.T;
    if (!std::isnan(dyn.endstop_deadline)) until = std::min(until, dyn.endstop_deadline);
    sleepUnlocked(lock, clock, until - clock.now());
    // The clock may land an ulp short of the end: finish the line rather than leave it "moving".
    commitTo(std::max(clock.now(), until));
  }
  // A line that ends now (nothing to do) settles at once instead of waiting for the next query.
  void settleIfDone() {
    if ((dyn.mode == MoveStatus::kMoving || dyn.mode == MoveStatus::kReferencing) &&
        dyn.t0 + dyn.profile.T <= dyn.time) {
      dyn.M = rigidFromCoords(dyn.q1, dyn.pivot);
      const bool hold = dyn.mode == MoveStatus::kMoving && dyn.hold_time != 0;
      stopMotion(dyn);
      if (hold) {
        dyn.mode = MoveStatus::kHolding;
        dyn.hold_until = dyn.time + dyn.hold_time;
      }
      record(dyn);
    }
  }
  // The reported pose (quantized) at the last update.
  StagePose reportedPose() const {
    const Rigid& M = view.time >= dyn.time ? view.M : dyn.M;
    return quantize(poseFromCoords(coordsFromRigid(M, dyn.pivot)), opt.limits);
  }
};

SimulatedStage::SimulatedStage(std::shared_ptr<Clock> clock, SimulatedStageOptions options)
    : clock_(std::move(clock)), state_(std::make_shared<State>()) {
  if (!clock_) throw Error("SimulatedStage: clock must not be null");
  options.validate();
  State& s = *state_;
  s.opt = options;
  s.command_timeout = options.command_timeout;
  s.referenced = options.referenced;
  s.dyn.pivot = options.pivot;
  s.dyn.pivot_mode = options.pivot_mode;
  const Status st = s.workspaceCheck(options.initial_pose, options.pivot);
  if (!st) throw Error("SimulatedStageOptions.initial_pose: " + st.message());
  s.dyn.M = rigidFromCoords(coordsFromPose(options.initial_pose), options.pivot);
  s.dyn.time = clock_->now();
  s.view = s.dyn;
  s.record(s.dyn);
}

bool SimulatedStage::isReferenced() const {
  Lock lock(state_->mutex);
  return state_->referenced;
}

Status SimulatedStage::reference() {
  Lock lock(state_->mutex);
  if (Status c = state_->claimCommand(); !c) return c;
  if (Status pre = state_->preamble(lock, *clock_, false); !pre) return pre;
  State& s = *state_;
  State::Dynamics& d = s.dyn;
  // Finding the marks takes reference_duration with the platform still, then it goes to pose zero, which
  // is FMp = I whatever the pivot.
  State::replaceMotion(d, MoveStatus::kReferencing);
  s.planLine(Coords{}, d.time + s.opt.reference_duration);
  d.hold_time = 0;
  s.referenced = false;
  s.settleIfDone();
  const unsigned stops_before = s.remote_stops;
  s.waitForMotion(lock, *clock_);
  if (d.endstop_latched) {
    d.endstop_latched = false;
    return Status(StatusCode::kEndstopReached, "a positioner reached an end stop while referencing");
  }
  if (Status c = s.cancelledWhileWaiting(stops_before, "referencing"); !c) return c;
  s.referenced = true;
  return Status::ok();
}

Status SimulatedStage::getPose(StagePose* pose) {
  if (!pose) return Status(StatusCode::kInvalidArgument, "getPose: pose must not be null");
  Lock lock(state_->mutex);
  const Status pre = state_->preamble(lock, *clock_, false, true);
  // The pose is filled even when an error is reported (except for a lost link), as the best knowledge.
  if (pre.code() == StatusCode::kTimeout || pre.code() == StatusCode::kCommunicationFailed ||
      pre.code() == StatusCode::kBusy)
    return pre;
  *pose = state_->reportedPose();
  if (!pre) return pre;
  if (!state_->referenced)
    return Status(StatusCode::kNotReferenced, "stage is not referenced: the pose is not trustworthy");
  return Status::ok();
}

Status SimulatedStage::move(const StagePose& target, const MoveOptions& options) {
  Lock lock(state_->mutex);
  if (Status c = state_->claimCommand(); !c) return c;
  if (Status pre = state_->preamble(lock, *clock_, true); !pre) return pre;
  State& s = *state_;
  State::Dynamics& d = s.dyn;
  if (std::isnan(options.hold_time) || options.hold_time == std::numeric_limits<double>::infinity())
    return Status(StatusCode::kInvalidArgument, "move: hold_time must be finite (or negative: hold forever)");
  const Status reach = s.workspaceCheck(target, d.pivot);
  if (!reach) {
    ++s.interventions;
    return reach;  // nothing moves, the motion in progress (if any) goes on
  }
  State::replaceMotion(d, MoveStatus::kMoving);
  s.planLine(coordsFromPose(quantize(target, s.opt.limits)), d.time);
  d.hold_time = options.hold_time;
  s.settleIfDone();
  if (!options.wait) return Status::ok();
  const unsigned stops_before = s.remote_stops;
  s.waitForMotion(lock, *clock_);
  if (d.endstop_latched) {
    d.endstop_latched = false;
    return Status(StatusCode::kEndstopReached, "a positioner reached an end stop during the move");
  }
  if (Status c = s.cancelledWhileWaiting(stops_before, "move"); !c) return c;
  if (options.hold_time > 0) {
    sleepUnlocked(lock, *clock_, options.hold_time);
    s.commitTo(clock_->now());
    if (Status c = s.cancelledWhileWaiting(stops_before, "hold after the move"); !c) return c;
  }
  return Status::ok();
}

Status SimulatedStage::setVelocity(const vpColVector& twist, TwistFrame frame, vpColVector* applied) {
  if (twist.size() != 6 || !allFinite(twist))
    return Status(StatusCode::kInvalidArgument, "setVelocity: twist must have 6 finite entries (v, w)");
  if (state_->opt.pose_targets_only)
    return Status(StatusCode::kNotSupported, "setVelocity: this stage takes only pose targets (move)");
  Lock lock(state_->mutex);
  if (Status c = state_->claimCommand(); !c) return c;
  if (Status pre = state_->preamble(lock, *clock_, true); !pre) return pre;
  State& s = *state_;
  State::Dynamics& d = s.dyn;
  const StageLimits& l = s.opt.limits;
  Vec3 v(twist[0], twist[1], twist[2]), w(twist[3], twist[4], twist[5]);
  bool saturated = false;
  // Scale the linear and the angular part as wholes: the direction of each is kept.
  if (v.norm() > l.max_linear_speed) {
    v *= l.max_linear_speed / v.norm();
    saturated = true;
  }
  if (w.norm() > l.max_angular_speed) {
    w *= l.max_angular_speed / w.norm();
    saturated = true;
  }
  if (saturated) ++s.interventions;
  if (d.mode == MoveStatus::kVelocityControl) {
    if (d.frame != frame) {  // same pivot point: only the axes change
      const Mat3 Rot = frame == TwistFrame::kPlatform ? Mat3(d.M.R.transpose()) : d.M.R;
      d.v = Rot * d.v;
      d.w = Rot * d.w;
    }
  } else {
    // From rest (or from a move, which is cut short: its velocity is not carried over).
    State::replaceMotion(d, MoveStatus::kVelocityControl);
  }
  d.frame = frame;
  d.v_cmd = v;
  d.w_cmd = w;
  d.cmd_time = d.time;  // renews the watchdog
  if (d.v.isZero(0) && d.w.isZero(0) && v.isZero(0) && w.isZero(0)) State::stopMotion(d);
  if (applied) {
    applied->resize(6);
    for (int i = 0; i < 3; ++i) {
      (*applied)[i] = v[i];
      (*applied)[i + 3] = w[i];
    }
  }
  return Status::ok();
}

bool SimulatedStage::supportsVelocity() const {
  return !state_->opt.pose_targets_only;
}

Status SimulatedStage::stop() {
  Lock lock(state_->mutex);
  state_->noteStop();
  const Status pre = state_->preamble(lock, *clock_, false);
  State::stopMotion(state_->dyn);  // a stop stops, whatever the link says
  return pre;
}

Status SimulatedStage::setCommandTimeout(double seconds) {
  if (!(seconds > 0))
    return Status(StatusCode::kInvalidArgument,
                  "setCommandTimeout: seconds must be positive (infinity: no watchdog)");
  Lock lock(state_->mutex);
  // From now on: the motion up to now ran with the old timeout.
  state_->commitTo(clock_->now());
  state_->command_timeout = seconds;
  return Status::ok();
}

double SimulatedStage::commandTimeout() const {
  Lock lock(state_->mutex);
  return state_->command_timeout;
}

Eigen::Vector3d SimulatedStage::pivot() const {
  Lock lock(state_->mutex);
  return state_->dyn.pivot;
}
PivotMode SimulatedStage::pivotMode() const {
  Lock lock(state_->mutex);
  return state_->dyn.pivot_mode;
}

Status SimulatedStage::setPivot(const Eigen::Vector3d& pivot, PivotMode mode) {
  if (!pivot.allFinite()) return Status(StatusCode::kInvalidArgument, "setPivot: pivot must be finite");
  Lock lock(state_->mutex);
  if (Status pre = state_->preamble(lock, *clock_, false); !pre) return pre;
  State& s = *state_;
  State::Dynamics& d = s.dyn;
  if (isMotion(d.mode)) return Status(StatusCode::kBusy, "setPivot: the stage is moving; stop it first");
  const StagePose pose = poseFromCoords(coordsFromRigid(d.M, pivot));
  const Status reach = s.workspaceCheck(pose, pivot);
  if (!reach) {
    ++s.interventions;
    return Status(StatusCode::kPoseUnreachable,
                  "setPivot: the current pose in the new pivot's chart: " + reach.message());
  }
  d.pivot = pivot;  // the platform (d.M) does not move
  d.pivot_mode = mode;
  return Status::ok();
}

bool SimulatedStage::isPoseReachable(const StagePose& pose) const {
  Lock lock(state_->mutex);
  return state_->workspaceCheck(pose, state_->dyn.pivot).isOk();
}

MoveStatus SimulatedStage::moveStatus() {
  Lock lock(state_->mutex);
  return state_->observe(clock_->now()).mode;
}

const StageLimits& SimulatedStage::limits() const {
  return state_->opt.limits;
}

vpHomogeneousMatrix SimulatedStage::platformPoseAt(double t) {
  Lock lock(state_->mutex);
  State& s = *state_;
  const double now = clock_->now();
  if (!std::isfinite(t)) t = now;  // a simulator's bug must not poison the state: read it at the clock
  if (t >= s.dyn.time) {
    if (t <= now) return vispFromRigid(s.observe(t).M);
    s.observe(now);
    State::Dynamics ahead = s.dyn;  // prediction: as if no command came before t
    s.advance(ahead, t, false);
    return vispFromRigid(ahead.M);
  }
  // The past: interpolate between the recorded states (geodesically: the substeps are short).
  const auto& h = s.history;
  if (h.empty() || t <= h.front().first) return vispFromRigid(h.empty() ? s.dyn.M : h.front().second);
  auto it = std::upper_bound(h.begin(), h.end(), t, [](double x, const auto& e) { return x < e.first; });
  if (it == h.end()) return vispFromRigid(s.dyn.M);
  const auto& b = *it;
  const auto& a = *(it - 1);
  const double span = b.first - a.first;
  const double f = span > 0 ? (t - a.first) / span : 1.0;
  Rigid M;
  M.p = a.second.p + f * (b.second.p - a.second.p);
  M.R = Eigen::Quaterniond(a.second.R).slerp(f, Eigen::Quaterniond(b.second.R)).toRotationMatrix();
  return vispFromRigid(M);
}

StagePose SimulatedStage::currentPose() const {
  Lock lock(state_->mutex);
  return state_->reportedPose();
}

vpMatrix SimulatedStage::jacobian(TwistFrame frame) {
  Lock lock(state_->mutex);
  const State::Dynamics& v = state_->observe(clock_->now());
  const Vec3 q = v.pivot_mode == PivotMode::kRelative ? Vec3(v.M.R * v.pivot + v.M.p) : v.pivot;
  const Eigen::Matrix<double, 6, 6> J = stageJacobian(q, v.M.R, frame);
  vpMatrix out(6, 6);
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) out[i][j] = J(i, j);
  return out;
}

void SimulatedStage::injectFault(StageFault fault, int count, double after_s) {
  Lock lock(state_->mutex);
  State& s = *state_;
  State::Dynamics& d = s.dyn;
  s.commitTo(clock_->now());
  if (count < 1) throw Error("SimulatedStage::injectFault: count must be at least 1");
  if (!(std::isfinite(after_s) && after_s >= 0))
    throw Error("SimulatedStage::injectFault: after_s must be non-negative and finite");
  using CF = State::CommandFault;
  switch (fault) {
    case StageFault::kNone:
      s.command_fault = CF::kNone;
      s.command_fault_count = 0;
      d.endstop_pending = 0;
      d.endstop_deadline = kNaN;
      break;
    case StageFault::kTimeout:
    case StageFault::kCommunicationFailed:
    case StageFault::kBusy:
      s.command_fault = fault == StageFault::kTimeout               ? CF::kTimeout
                        : fault == StageFault::kCommunicationFailed ? CF::kCommunicationFailed
                                                                    : CF::kBusy;
      s.command_fault_count = count;
      break;
    case StageFault::kEndstop:
      d.endstop_pending = count;
      d.endstop_after = after_s;
      d.endstop_deadline = isMotion(d.mode) ? d.time + after_s : kNaN;
      break;
    case StageFault::kNotReferenced:
      State::stopMotion(d);
      s.referenced = false;
      break;
  }
}

int SimulatedStage::limitInterventions() const {
  Lock lock(state_->mutex);
  return state_->interventions + state_->dyn.boundary_stops;
}

int SimulatedStage::watchdogStops() {
  Lock lock(state_->mutex);
  return state_->observe(clock_->now()).watchdog_stops;
}

}  // namespace semvs
