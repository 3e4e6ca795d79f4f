#include "semvs/devices/sample_motion.hpp"

#include "semvs/core/echo.hpp"
#include "semvs/core/pose.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <set>
#include <sstream>

namespace semvs {
namespace {

// A number in [lo, hi] (NaN and infinities refused); the spec is echoed cut, it comes from a command line.
double parseNumber(const std::string& spec, const std::string& key, const std::string& text, double lo,
                   double hi, const std::string& unit) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || !std::isfinite(v) || v < lo || v > hi) {
    std::ostringstream range;
    range << "a finite number in [" << lo << ", " << hi << "] " << unit;
    throw Error("motion '" + echoed(spec) + "': " + key + " = '" + echoed(text) + "': expected " +
                range.str());
  }
  return v;
}

int parseAxis(const std::string& spec, const std::string& text) {
  if (text == "x") return 0;
  if (text == "y") return 1;
  if (text == "z") return 2;
  throw Error("motion '" + echoed(spec) + "': axis = '" + echoed(text) + "': expected x, y or z");
}

}  // namespace

vpColVector SampleMotion::twistAt(double t) const {
  vpColVector twist(6, 0.0);
  if (kind == Kind::kSine) twist[axis] = max_speed * std::sin(2 * kPi * t / period);
  if (kind == Kind::kRotate) twist[3 + axis] = deg2rad(speed_deg);
  return twist;
}

std::string SampleMotion::toString() const {
  const char* ax = axis == 0 ? "x" : axis == 1 ? "y" : "z";
  char buf[200];
  if (kind == Kind::kSine) {
    std::snprintf(buf, sizeof buf, "sine:axis=%s,max_speed=%g,period=%g", ax, max_speed, period);
  } else if (kind == Kind::kRotate) {
    std::snprintf(buf, sizeof buf, "rotate:axis=%s,speed_deg=%g", ax, speed_deg);
    std::string s = buf;
    if (has_pivot) {
      std::snprintf(buf, sizeof buf, ",pivot=%g;%g;%g", pivot.x(), pivot.y(), pivot.z());
      s += buf;
    }
    return s;
  } else {
    return "none";
  }
  return buf;
}

SampleMotion parseSampleMotion(const std::string& spec) {
  SampleMotion m;
  if (spec.empty() || spec == "none") return m;
  const std::string shown = echoed(spec);
  const size_t colon = spec.find(':');
  const std::string kind = spec.substr(0, colon);
  if (kind == "sine")
    m.kind = SampleMotion::Kind::kSine;
  else if (kind == "rotate")
    m.kind = SampleMotion::Kind::kRotate;
  else
    throw Error("motion '" + shown + "': expected none, sine:... or rotate:...");
  bool have_speed = false;
  std::set<std::string> seen;
  std::stringstream ss(colon == std::string::npos ? std::string() : spec.substr(colon + 1));
  std::string item;
  while (std::getline(ss, item, ',')) {
    const size_t eq = item.find('=');
    if (eq == std::string::npos)
      throw Error("motion '" + shown + "': '" + echoed(item) + "' is not key=value");
    const std::string key = item.substr(0, eq), value = item.substr(eq + 1);
    // A key given twice would have the last win without a word: the user meant one of them.
    if (!seen.insert(key).second)
      throw Error("motion '" + shown + "': key '" + echoed(key) + "' is given twice");
    if (key == "axis") {
      m.axis = parseAxis(spec, value);
    } else if (m.kind == SampleMotion::Kind::kSine && key == "max_speed") {
      m.max_speed = parseNumber(spec, key, value, -kMaxMotionSpeed, kMaxMotionSpeed, "m/s");
      have_speed = true;
    } else if (m.kind == SampleMotion::Kind::kSine && key == "period") {
      m.period = parseNumber(spec, key, value, kMinMotionPeriod, kMaxMotionPeriod, "s");
    } else if (m.kind == SampleMotion::Kind::kRotate && key == "speed_deg") {
      m.speed_deg = parseNumber(spec, key, value, -kMaxMotionSpeedDeg, kMaxMotionSpeedDeg, "deg/s");
      have_speed = true;
    } else if (m.kind == SampleMotion::Kind::kRotate && key == "pivot") {
      std::stringstream ps(value);
      std::string c;
      int i = 0;
      while (std::getline(ps, c, ';')) {
        if (i > 2) throw Error("motion '" + shown + "': pivot needs three values x;y;z (metres)");
        m.pivot[i++] = parseNumber(spec, "pivot", c, -kMaxMotionPivot, kMaxMotionPivot, "m");
      }
      if (i != 3) throw Error("motion '" + shown + "': pivot needs three values x;y;z (metres)");
      m.has_pivot = true;
    } else {
      throw Error("motion '" + shown + "': unknown key '" + echoed(key) + "' for " + kind);
    }
  }
  if (!have_speed)
    throw Error("motion '" + shown + "': missing " +
                (m.kind == SampleMotion::Kind::kSine ? "max_speed" : "speed_deg"));
  return m;
}

Status SampleMotion::check(const StageLimits& limits, double frame_time) const {
  auto refuse = [](const std::string& what, double got, double bound, const std::string& unit) {
    std::ostringstream os;
    os << what << " " << got << " " << unit << " exceeds the stage's " << bound << " " << unit;
    return Status(StatusCode::kInvalidArgument, os.str());
  };
  if (kind == Kind::kSine) {
    const double speed = std::abs(max_speed);
    if (speed > limits.max_linear_speed) return refuse("max_speed", speed, limits.max_linear_speed, "m/s");
    const double acceleration = speed * 2 * kPi / period;
    if (acceleration > limits.max_linear_acceleration)
      return refuse("the peak acceleration max_speed 2 pi / period =", acceleration,
                    limits.max_linear_acceleration, "m/s^2");
    // v = V sin(2 pi t / T) moves the stage over [0, V T / pi] along the axis.
    const double stroke = speed * period / kPi,
                 travel = limits.max.toArray()[axis] - limits.min.toArray()[axis];
    if (stroke > travel) return refuse("the stroke max_speed period / pi =", stroke, travel, "m of travel");
    // One velocity command a frame: a period under two frames is aliased into another motion.
    if (period < 2 * frame_time) {
      std::ostringstream os;
      os << "period " << period << " s is shorter than two frames (" << 2 * frame_time
         << " s): one command a frame cannot follow it";
      return Status(StatusCode::kInvalidArgument, os.str());
    }
  }
  if (kind == Kind::kRotate && std::abs(deg2rad(speed_deg)) > limits.max_angular_speed)
    return refuse("speed_deg", std::abs(speed_deg), rad2deg(limits.max_angular_speed), "deg/s");
  return Status::ok();
}

MovingSampleMicroscope::MovingSampleMicroscope(Microscope& inner, Stage& stage, const SampleMotion& motion,
                                               std::shared_ptr<Clock> clock)
    : ForwardingMicroscope(inner), stage_(stage), motion_(motion), clock_(std::move(clock)) {
  if (!clock_) throw Error("MovingSampleMicroscope: a clock is needed");
  if (motion_.has_pivot) {
    const Status s = stage_.setPivot(motion_.pivot, PivotMode::kFixed);
    if (!s) throw Error("MovingSampleMicroscope: cannot set the pivot: " + s.toString());
  }
}

MovingSampleMicroscope::~MovingSampleMicroscope() {
  if (motion_.kind != SampleMotion::Kind::kNone) stage_.stop();
  if (!std::isnan(previous_timeout_)) stage_.setCommandTimeout(previous_timeout_);
}

double MovingSampleMicroscope::motionTime() const {
  return t0_ < 0 ? 0.0 : clock_->now() - t0_;
}

Status MovingSampleMicroscope::acquire(Frame* frame) {
  if (stage_status_.code() == StatusCode::kStopped) return stage_status_;
  if (motion_.kind != SampleMotion::Kind::kNone) {
    if (t0_ < 0) t0_ = clock_->now();
    // The command is renewed once a frame: a frame that does not come stops the stage (the watchdog).
    if (std::isnan(previous_timeout_)) previous_timeout_ = stage_.commandTimeout();
    if (const Status st = stage_.setCommandTimeout(commandTimeoutForPeriod(inner_.frameTime()));
        !st && st.code() != StatusCode::kNotSupported) {
      // A stage that refuses its watchdog is a stage fault: stop it, the autofocus reports the stage's words.
      stage_status_ = st;
      stage_.stop();
      return st;
    }
    // One command per frame, for the middle of the scan: a piecewise-constant approximation of the profile.
    stage_status_ =
        stage_.setVelocity(motion_.twistAt(motionTime() + 0.5 * inner_.frameTime()), TwistFrame::kBase);
    if (!stage_status_) {
      // The last command's fate is unknown to the caller: the stage must not carry on with it.
      stage_.stop();
      return stage_status_;
    }
  }
  return inner_.acquire(frame);
}

}  // namespace semvs
