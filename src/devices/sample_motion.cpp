#include "semvs/devices/sample_motion.hpp"

#include "semvs/core/echo.hpp"
#include "semvs/core/pose.hpp"

#include <array>
#include <cctype>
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

int parseAxis(const std::string& spec, const std::string& text, bool ramp) {
  if (text == "x") return 0;
  if (text == "y") return 1;
  if (text == "z") return 2;
  if (ramp && text == "rz") return 5;
  throw Error("motion '" + echoed(spec) + "': axis = '" + echoed(text) + "': expected x, y" +
              (ramp ? ", z or rz" : " or z"));
}

const char* axisName(int axis) {
  static const char* names[] = {"x", "y", "z", "rx", "ry", "rz"};
  return names[axis];
}

// One term "kind:key=value,...": `spec` is the whole motion, for the messages.
MotionTerm parseTerm(const std::string& spec, const std::string& text) {
  MotionTerm m;
  const std::string shown = echoed(spec);
  const size_t colon = text.find(':');
  const std::string kind = text.substr(0, colon);
  if (kind == "sine")
    m.kind = MotionTerm::Kind::kSine;
  else if (kind == "rotate")
    m.kind = MotionTerm::Kind::kRotate;
  else if (kind == "ramp")
    m.kind = MotionTerm::Kind::kRamp;
  else
    throw Error("motion '" + shown + "': '" + echoed(kind) +
                "': expected none, sine:..., rotate:... or ramp:...");
  std::string ramp_speed;  // checked once the axis (and so the unit) is known
  bool have_speed = false;
  std::set<std::string> seen;
  std::stringstream ss(colon == std::string::npos ? std::string() : text.substr(colon + 1));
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
      m.axis = parseAxis(spec, value, m.kind == MotionTerm::Kind::kRamp);
    } else if (m.kind == MotionTerm::Kind::kSine && key == "max_speed") {
      m.max_speed = parseNumber(spec, key, value, -kMaxMotionSpeed, kMaxMotionSpeed, "m/s");
      have_speed = true;
    } else if (m.kind == MotionTerm::Kind::kSine && key == "period") {
      m.period = parseNumber(spec, key, value, kMinMotionPeriod, kMaxMotionPeriod, "s");
    } else if (m.kind == MotionTerm::Kind::kRotate && key == "speed_deg") {
      m.speed_deg = parseNumber(spec, key, value, -kMaxMotionSpeedDeg, kMaxMotionSpeedDeg, "deg/s");
      have_speed = true;
    } else if (m.kind == MotionTerm::Kind::kRamp && key == "speed") {
      ramp_speed = value;
      have_speed = true;
    } else if (m.kind == MotionTerm::Kind::kRotate && key == "pivot") {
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
                (m.kind == MotionTerm::Kind::kSine     ? "max_speed"
                 : m.kind == MotionTerm::Kind::kRotate ? "speed_deg"
                                                       : "speed") +
                " in " + echoed(kind));
  // A ramp moves the stage for as long as the run lasts: its axis is not left to a default.
  if (m.kind == MotionTerm::Kind::kRamp && !seen.count("axis"))
    throw Error("motion '" + shown + "': missing axis in ramp (x, y, z or rz)");
  if (m.kind == MotionTerm::Kind::kRamp)
    m.speed = m.axis == 5 ? parseNumber(spec, "speed", ramp_speed, -kMaxMotionSpeedDeg, kMaxMotionSpeedDeg,
                                        "deg/s (axis rz)")
                          : parseNumber(spec, "speed", ramp_speed, -kMaxMotionSpeed, kMaxMotionSpeed, "m/s");
  return m;
}

Status refuse(const std::string& what, double got, double bound, const std::string& unit) {
  std::ostringstream os;
  os << what << " " << got << " " << unit << " exceeds the stage's " << bound << " " << unit;
  return Status(StatusCode::kInvalidArgument, os.str());
}

// One term against the stage (see SampleMotion::check).
Status checkTerm(const MotionTerm& m, const StageLimits& limits, double frame_time, double duration) {
  if (m.kind == MotionTerm::Kind::kSine) {
    const double speed = std::abs(m.max_speed);
    if (speed > limits.max_linear_speed) return refuse("max_speed", speed, limits.max_linear_speed, "m/s");
    const double acceleration = speed * 2 * kPi / m.period;
    if (acceleration > limits.max_linear_acceleration)
      return refuse("the peak acceleration max_speed 2 pi / period =", acceleration,
                    limits.max_linear_acceleration, "m/s^2");
    // v = V sin(2 pi t / T) moves the stage over [0, V T / pi] along the axis.
    const double stroke = speed * m.period / kPi,
                 travel = limits.max.toArray()[m.axis] - limits.min.toArray()[m.axis];
    if (stroke > travel) return refuse("the stroke max_speed period / pi =", stroke, travel, "m of travel");
    // One velocity command a frame: a period under two frames is aliased into another motion.
    if (m.period < 2 * frame_time) {
      std::ostringstream os;
      os << "period " << m.period << " s is shorter than two frames (" << 2 * frame_time
         << " s): one command a frame cannot follow it";
      return Status(StatusCode::kInvalidArgument, os.str());
    }
  }
  if (m.kind == MotionTerm::Kind::kRotate && std::abs(deg2rad(m.speed_deg)) > limits.max_angular_speed)
    return refuse("speed_deg", std::abs(m.speed_deg), rad2deg(limits.max_angular_speed), "deg/s");
  if (m.kind == MotionTerm::Kind::kRamp) {
    const bool rz = m.axis == 5;
    const double speed = std::abs(rz ? deg2rad(m.speed) : m.speed),
                 bound = rz ? limits.max_angular_speed : limits.max_linear_speed;
    if (speed > bound)
      return rz ? refuse("ramp speed", std::abs(m.speed), rad2deg(bound), "deg/s")
                : refuse("ramp speed", speed, bound, "m/s");
    // StagePose holds its angles in degrees.
    const double travel = limits.max.toArray()[m.axis] - limits.min.toArray()[m.axis],
                 covered = std::abs(m.speed) * duration;
    if (duration > 0 && covered > travel) {
      std::ostringstream os;
      os << "the ramp along " << axisName(m.axis) << " covers " << covered << (rz ? " deg" : " m") << " in "
         << duration << " s, more than the stage's travel of " << travel << (rz ? " deg" : " m");
      return Status(StatusCode::kInvalidArgument, os.str());
    }
  }
  return Status::ok();
}

}  // namespace

vpColVector MotionTerm::twistAt(double t) const {
  vpColVector twist(6, 0.0);
  if (kind == Kind::kSine) twist[axis] = max_speed * std::sin(2 * kPi * t / period);
  if (kind == Kind::kRotate) twist[3 + axis] = deg2rad(speed_deg);
  if (kind == Kind::kRamp) twist[axis] = axis == 5 ? deg2rad(speed) : speed;
  return twist;
}

std::string MotionTerm::toString() const {
  char buf[200];
  if (kind == Kind::kSine) {
    std::snprintf(buf, sizeof buf, "sine:axis=%s,max_speed=%g,period=%g", axisName(axis), max_speed, period);
  } else if (kind == Kind::kRamp) {
    std::snprintf(buf, sizeof buf, "ramp:axis=%s,speed=%g", axisName(axis), speed);
  } else {
    std::snprintf(buf, sizeof buf, "rotate:axis=%s,speed_deg=%g", axisName(axis), speed_deg);
    std::string s = buf;
    if (has_pivot) {
      std::snprintf(buf, sizeof buf, ",pivot=%g;%g;%g", pivot.x(), pivot.y(), pivot.z());
      s += buf;
    }
    return s;
  }
  return buf;
}

const MotionTerm* SampleMotion::pivotTerm() const {
  for (const MotionTerm& m : terms)
    if (m.has_pivot) return &m;
  return nullptr;
}

vpColVector SampleMotion::twistAt(double t) const {
  vpColVector twist(6, 0.0);
  for (const MotionTerm& m : terms) twist += m.twistAt(t);
  return twist;
}

std::string SampleMotion::toString() const {
  if (terms.empty()) return "none";
  std::string s;
  for (const MotionTerm& m : terms) s += (s.empty() ? "" : "+") + m.toString();
  return s;
}

SampleMotion parseSampleMotion(const std::string& spec) {
  SampleMotion motion;
  if (spec.empty() || spec == "none") return motion;
  // A '+' before a letter joins terms; in "1e+3" it belongs to the number.
  size_t begin = 0;
  for (size_t i = 0; i <= spec.size(); ++i) {
    if (i < spec.size() &&
        !(spec[i] == '+' && i + 1 < spec.size() && std::isalpha(static_cast<unsigned char>(spec[i + 1]))))
      continue;
    motion.terms.push_back(parseTerm(spec, spec.substr(begin, i - begin)));
    begin = i + 1;
  }
  int pivots = 0;
  for (const MotionTerm& m : motion.terms) pivots += m.has_pivot;
  if (pivots > 1)
    throw Error("motion '" + echoed(spec) + "': " + std::to_string(pivots) +
                " pivots: the stage turns about one point, so a sum holds one pivot at most");
  return motion;
}

namespace {

// The stage coordinate (StagePose::toArray: x, y, z in m, rx, ry, rz in deg) a term moves, and the range
// of its displacement over [0, duration].
int coordinateOf(const MotionTerm& m) {
  return m.kind == MotionTerm::Kind::kRotate ? 3 + m.axis : m.axis;
}
std::array<double, 2> displacementRange(const MotionTerm& m, double duration) {
  double d = 0;
  if (m.kind == MotionTerm::Kind::kRamp) d = m.speed * duration;
  if (m.kind == MotionTerm::Kind::kRotate) d = m.speed_deg * duration;
  if (m.kind == MotionTerm::Kind::kSine) {
    // x(t) = V P / (2 pi) (1 - cos(2 pi t / P)): its extreme by t = P / 2.
    const double t = std::min(duration, 0.5 * m.period);
    d = m.max_speed * m.period / (2 * kPi) * (1 - std::cos(2 * kPi * t / m.period));
  }
  return {std::min(0.0, d), std::max(0.0, d)};
}

}  // namespace

Status SampleMotion::check(const StageLimits& limits, double frame_time, double duration,
                           const StagePose* start) const {
  double linear = 0, angular = 0;  // the terms' peak speeds summed: a bound on the sum's
  for (const MotionTerm& m : terms) {
    if (const Status st = checkTerm(m, limits, frame_time, duration); !st) return st;
    if (m.kind == MotionTerm::Kind::kSine) linear += std::abs(m.max_speed);
    if (m.kind == MotionTerm::Kind::kRamp)
      (m.axis == 5 ? angular : linear) += std::abs(m.axis == 5 ? deg2rad(m.speed) : m.speed);
    if (m.kind == MotionTerm::Kind::kRotate) angular += std::abs(deg2rad(m.speed_deg));
  }
  if (terms.size() > 1 && linear > limits.max_linear_speed)
    return refuse("the terms' peak speeds summed,", linear, limits.max_linear_speed, "m/s");
  if (terms.size() > 1 && angular > limits.max_angular_speed)
    return refuse("the terms' angular speeds summed,", rad2deg(angular), rad2deg(limits.max_angular_speed),
                  "deg/s");
  if (!start || !(duration > 0)) return Status::ok();
  std::array<double, 6> lo{}, hi{};
  for (const MotionTerm& m : terms) {
    const auto r = displacementRange(m, duration);
    lo[coordinateOf(m)] += r[0], hi[coordinateOf(m)] += r[1];
  }
  const auto p = start->toArray(), pmin = limits.min.toArray(), pmax = limits.max.toArray();
  for (int a = 0; a < 6; ++a) {
    const double reach = p[a] + hi[a] > pmax[a] ? p[a] + hi[a] : p[a] + lo[a] < pmin[a] ? p[a] + lo[a] : NAN;
    if (std::isnan(reach)) continue;
    std::ostringstream os;
    os << "the motion takes " << axisName(a) << " from " << p[a] << " to " << reach << (a < 3 ? " m" : " deg")
       << " within " << duration << " s, beyond the stage's range [" << pmin[a] << ", " << pmax[a] << "]";
    return Status(StatusCode::kInvalidArgument, os.str());
  }
  return Status::ok();
}

MovingSampleMicroscope::MovingSampleMicroscope(Microscope& inner, Stage& stage, const SampleMotion& motion,
                                               std::shared_ptr<Clock> clock)
    : ForwardingMicroscope(inner), stage_(stage), motion_(motion), clock_(std::move(clock)) {
  if (!clock_) throw Error("MovingSampleMicroscope: a clock is needed");
  if (const MotionTerm* p = motion_.pivotTerm()) {
    const Status s = stage_.setPivot(p->pivot, PivotMode::kFixed);
    if (!s) throw Error("MovingSampleMicroscope: cannot set the pivot: " + s.toString());
  }
}

MovingSampleMicroscope::~MovingSampleMicroscope() {
  if (motion_.moving()) stage_.stop();
  if (!std::isnan(previous_timeout_)) stage_.setCommandTimeout(previous_timeout_);
}

double MovingSampleMicroscope::motionTime() const {
  return t0_ < 0 ? 0.0 : clock_->now() - t0_;
}

Status MovingSampleMicroscope::acquire(Frame* frame) {
  if (stage_status_.code() == StatusCode::kStopped) return stage_status_;
  if (motion_.moving()) {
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
