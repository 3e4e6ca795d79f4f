// Fault soak: randomized episodes of the hybrid servo and of the five autofocus methods on the simulator
// (256x192 frames so that an episode is cheap), with SEM and stage faults injected at random frames, starts
// within micrometres of the stage limits, and random seeds. Counts what must never happen: stage-limit
// violations (every command and every reached pose, CheckingStage), untyped stops (a reason outside the
// typed ones, an empty message, a fault without a status), escaped exceptions, NaN commands, hangs (an
// episode beyond a wall-clock or a simulated-time bound), a stage left moving after the run, and a working
// distance left elsewhere than the result says without a word; and a controller that stops sending commands
// (abandoned episodes): the stage's watchdog must stop it within the command timeout. Each count must be
// zero.
//   SEMVS_SOAK_EPISODES=N (default below: about 3 min on one core), SEMVS_SOAK_SEED=S (default 1).
#include "semvs/autofocus/dynamic_autofocus.hpp"
#include "semvs/autofocus/fit_autofocus.hpp"
#include "semvs/autofocus/golden_autofocus.hpp"
#include "semvs/autofocus/servo_autofocus.hpp"
#include "semvs/autofocus/sweep_autofocus.hpp"
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/sample_motion.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"

#include "checking_stage.hpp"
#include "semvs/devices/forwarding_microscope.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <vector>

namespace semvs {
namespace {

constexpr int kDefaultEpisodes = 1800;  // ~0.05 s of CPU each: about 90 s on one idle core
constexpr double kWallBound = 30.0;     // seconds of wall clock per episode
constexpr double kSimBound = 1500.0;    // seconds of simulated time per episode

// (u - 1/2) in x, y, z, one draw per statement: the episodes must not depend on the compiler's order of a
// call's arguments.
Eigen::Vector3d centredDraw(std::uniform_real_distribution<double>& u, std::mt19937_64& rng) {
  const double x = u(rng) - 0.5, y = u(rng) - 0.5, z = u(rng) - 0.5;
  return {x, y, z};
}

int envInt(const char* name, int fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : fallback;
}

// One fault, armed before the `at_frame`-th acquire() of the episode.
struct Fault {
  int at_frame = 0;
  bool on_stage = false;
  SemFault sem = SemFault::kNone;
  StageFault stage = StageFault::kNone;
  int count = 1;
  double after_s = 0;
  std::string toString() const {
    static const char* sem_names[] = {"none", "frame timeout", "set refused", "blank frame",
                                      "saturated frame"};
    static const char* stage_names[] = {"none",    "timeout",        "communication",
                                        "endstop", "not referenced", "busy"};
    return std::string(on_stage ? "stage " : "SEM ") +
           (on_stage ? stage_names[static_cast<int>(stage)] : sem_names[static_cast<int>(sem)]) + " x" +
           std::to_string(count) + " at frame " + std::to_string(at_frame);
  }
};

std::vector<Fault> randomFaults(std::mt19937_64& rng, int horizon) {
  std::vector<Fault> faults;
  const int n = std::uniform_int_distribution<int>(0, 2)(rng);  // 0, 1 or 2 faults per episode
  for (int i = 0; i < n; ++i) {
    Fault f;
    f.at_frame = std::uniform_int_distribution<int>(0, horizon - 1)(rng);
    f.on_stage = rng() & 1u;
    f.count = std::uniform_int_distribution<int>(1, 4)(rng);
    if (f.on_stage) {
      f.stage = static_cast<StageFault>(std::uniform_int_distribution<int>(1, 5)(rng));
      f.after_s = std::uniform_real_distribution<double>(0, 0.2)(rng);
    } else {
      f.sem = static_cast<SemFault>(std::uniform_int_distribution<int>(1, 4)(rng));
    }
    faults.push_back(f);
  }
  return faults;
}

// The SEM as the algorithms see it: arms the scheduled faults, checks every setting for NaN, and has the
// stage's pose checked after every frame.
class FaultyMicroscope : public ForwardingMicroscope {
 public:
  FaultyMicroscope(Simulation& sim, test::CheckingStage& checked, std::vector<Fault> faults)
      : ForwardingMicroscope(*sim.sem), sim_(sim), checked_(checked), faults_(std::move(faults)) {}
  Status acquire(Frame* frame) override {
    for (const Fault& f : faults_) {
      if (f.at_frame != acquires) continue;
      if (f.on_stage)
        sim_.stage->injectFault(f.stage, f.count, f.after_s);
      else
        sim_.sem->injectFault(f.sem, f.count);
    }
    ++acquires;
    const Status s = inner_.acquire(frame);
    checked_.checkPose();
    return s;
  }
  Status setWorkingDistance(double m) override {
    if (!std::isfinite(m)) ++nan_settings;
    return inner_.setWorkingDistance(m);
  }
  int acquires = 0, nan_settings = 0;

 private:
  Simulation& sim_;
  test::CheckingStage& checked_;
  std::vector<Fault> faults_;
};

struct Counts {
  std::map<std::string, int> runs;   // per episode kind
  std::map<std::string, int> stops;  // per kind and reason
  int limit_violations = 0, untyped_stops = 0, exceptions = 0, nan_commands = 0, hangs = 0;
  int left_moving = 0, silent_working_distance = 0, watchdog_late = 0;
  std::vector<std::string> notes;
  void note(int* counter, const std::string& what) {
    ++*counter;
    addNote(what);
  }
  void addNote(const std::string& what) {
    if (notes.size() < 20) notes.push_back(what);
  }
};

// Limits a few micrometres (or tenths of a degree) beyond the start and goal on some axes, on either side.
StageLimits limitsNear(const StagePose& a, const StagePose& b, std::mt19937_64& rng) {
  StageLimits l;
  std::uniform_real_distribution<double> u(0, 1);
  double* lo[6] = {&l.min.x, &l.min.y, &l.min.z, &l.min.rx_deg, &l.min.ry_deg, &l.min.rz_deg};
  double* hi[6] = {&l.max.x, &l.max.y, &l.max.z, &l.max.rx_deg, &l.max.ry_deg, &l.max.rz_deg};
  const double pa[6] = {a.x, a.y, a.z, a.rx_deg, a.ry_deg, a.rz_deg};
  const double pb[6] = {b.x, b.y, b.z, b.rx_deg, b.ry_deg, b.rz_deg};
  for (int i = 0; i < 6; ++i) {
    const double scale = i < 3 ? 1e-6 : 0.1;  // a micrometre, a tenth of a degree
    // The range must hold the home pose (zero) too.
    if (u(rng) < 0.5) *lo[i] = std::min({pa[i], pb[i], 0.0}) - scale * (0.2 + 5 * u(rng));
    if (u(rng) < 0.5) *hi[i] = std::max({pa[i], pb[i], 0.0}) + scale * (0.2 + 5 * u(rng));
  }
  return l;
}

Scene baseScene() {
  Scene s = loadScene(test::dataPath("scenes/default.yaml"));
  s.sem.width = 256, s.sem.height = 192;
  return s;
}

const char* kKinds[] = {"servo", "sweep", "golden", "fit", "focus-servo", "dynamic", "abandoned"};
constexpr int kKindCount = 7;

void checkStageStopped(Simulation& sim, Counts* c, const std::string& tag) {
  const vpHomogeneousMatrix before = sim.stage->platformPoseAt(sim.clock->now());
  sim.clock->advance(0.5);
  const vpHomogeneousMatrix later = sim.stage->platformPoseAt(sim.clock->now());
  double d = 0;
  for (unsigned i = 0; i < 3; ++i)
    for (unsigned j = 0; j < 4; ++j) d = std::max(d, std::abs(later[i][j] - before[i][j]));
  if (sim.stage->moveStatus() != MoveStatus::kStopped || d > 0)
    c->note(&c->left_moving, tag + ": stage moving");
}

void servoEpisode(const Scene& base, const std::shared_ptr<const SampleTexture>& texture,
                  std::mt19937_64& rng, Counts* c, const std::string& tag, double* sim_time) {
  Scene scene = base;
  scene.sem.seed = rng();
  std::uniform_real_distribution<double> u(-1, 1);
  const StagePose desired = scene.stage.desired_pose;
  StagePose start = desired;
  start.x += 10e-6 * u(rng), start.y += 10e-6 * u(rng), start.z += 30e-6 * u(rng);
  start.rx_deg += 1.5 * u(rng), start.ry_deg += 1.5 * u(rng), start.rz_deg += 5 * u(rng);
  SimulatedStageOptions so;
  // Half the episodes near the limits; the others have the whole travel, so that runs converge too.
  if (rng() & 1u) so.limits = limitsNear(desired, start, rng);
  scene.stage.initial_pose = desired;
  Simulation sim = makeSimulation(scene, texture, so);
  HybridServoOptions options;
  options.max_iterations = 200;
  // The faults strike the run, not the desired view (taken before the faulty microscope is in place): the
  // depth response's scan of up to 120 more frames per episode would double the soak's cost and test
  // nothing more here; the servo then takes the beam model's slope, as it does for a view without one.
  options.measure_depth_response = false;
  DesiredView view;
  Status st = acquireDesired(*sim.sem, options, 4, sim.sampleInSem(sim.clock->now()), &view);
  if (!st) throw Error("acquireDesired: " + st.toString());
  st = sim.stage->move(start);
  if (!st) throw Error("move to the start: " + st.toString());
  test::CheckingStage stage(*sim.stage, [&sim] {
    sim.stage->platformPoseAt(sim.clock->now());
    return sim.stage->currentPose();
  });
  FaultyMicroscope sem(sim, stage, randomFaults(rng, 60));
  const CameraModel cam = sim.sem->parallelCamera();
  HybridServo servo(sem, stage, sim.cMf, cam, beamModelFromSettings(scene.sem), options);
  servo.setDesired(view);
  const ServoSummary s = servo.run();
  ++c->stops["servo: " + std::string(toString(s.stop_reason))];
  if (std::string(toString(s.stop_reason)) == "?" || s.message.empty())
    c->note(&c->untyped_stops, tag + ": " + s.toString());
  c->limit_violations += stage.counts.command_violations + stage.counts.pose_violations;
  for (const std::string& n : stage.counts.notes) c->addNote(tag + ": " + n);
  c->nan_commands += stage.counts.nan_commands + sem.nan_settings;
  const bool at_w = sim.sem->workingDistance() == view.working_distance;
  if (at_w != s.working_distance_restored || (!at_w && s.message.find("not restored") == std::string::npos))
    c->note(&c->silent_working_distance, tag + ": " + s.toString());
  checkStageStopped(sim, c, tag);
  *sim_time = sim.clock->now();
}

AutofocusResult runMethod(int kind, Microscope& m, double dof, std::mt19937_64& rng) {
  switch (kind) {
    case 1:
      return sweepAutofocus(m);
    case 2: {
      GoldenOptions o;
      o.scale.depth_of_field = dof;
      return goldenAutofocus(m, o);
    }
    case 3: {
      FitOptions o;
      o.scale.depth_of_field = dof;
      return fitAutofocus(m, o);
    }
    case 4: {
      ServoOptions o;
      o.scale.depth_of_field = dof;
      return servoAutofocus(m, o);
    }
    default: {
      DynamicAutofocusOptions o = rng() & 1u ? improvedOptions() : paperOptions();
      o.scale.depth_of_field = dof;
      o.seed = rng();
      DynamicRunOptions r;
      r.frames = 60;
      return runDynamicAutofocus(m, o, r).summary;
    }
  }
}

bool isFaultStop(AutofocusStop s) {
  return s != AutofocusStop::kConverged && s != AutofocusStop::kFinished && s != AutofocusStop::kFrameBudget;
}

void autofocusEpisode(int kind, const Scene& base, const std::shared_ptr<const SampleTexture>& texture,
                      std::mt19937_64& rng, Counts* c, const std::string& tag, double* sim_time) {
  Scene scene = base;
  scene.sem.seed = rng();
  std::uniform_real_distribution<double> u(-1, 1);
  StagePose start;
  start.x = 2e-6 * u(rng), start.y = 2e-6 * u(rng), start.z = 5e-6 * u(rng);
  SimulatedStageOptions so;
  so.limits = limitsNear(start, start, rng);
  scene.stage.initial_pose = start;
  Simulation sim = makeSimulation(scene, texture, so);
  const double dof = scene.sem.depthOfField();
  Status st = sim.sem->setWorkingDistance(sim.sem->workingDistance() + 4 * dof * u(rng));
  if (!st) throw Error("initial defocus: " + st.toString());
  test::CheckingStage stage(*sim.stage, [&sim] {
    sim.stage->platformPoseAt(sim.clock->now());
    return sim.stage->currentPose();
  });
  FaultyMicroscope sem(sim, stage, randomFaults(rng, 25));
  SampleMotion motion;
  if (kind == 5 || (rng() & 1u)) {
    MotionTerm sine;
    sine.kind = MotionTerm::Kind::kSine;
    sine.axis = static_cast<int>(rng() % 3);
    sine.max_speed = (kind == 5 ? 20e-6 : 5e-6) * (0.2 + std::abs(u(rng)));
    sine.period = 5 + 15 * std::abs(u(rng));
    motion.terms.push_back(sine);
  }
  AutofocusResult r;
  {
    MovingSampleMicroscope moving(sem, stage, motion, sim.clock);
    r = runMethod(kind, moving, dof, rng);
  }
  ++c->stops[std::string(kKinds[kind]) + ": " + toString(r.stop)];
  const bool fault = isFaultStop(r.stop);
  if (std::string(toString(r.stop)) == "?" || fault == r.status.isOk() ||
      (fault && r.status.message().empty()))
    c->note(&c->untyped_stops, tag + ": " + r.summary());
  c->limit_violations += stage.counts.command_violations + stage.counts.pose_violations;
  for (const std::string& n : stage.counts.notes) c->addNote(tag + ": " + n);
  c->nan_commands += stage.counts.nan_commands + sem.nan_settings;
  // Where the result says focus was left is where it is (a fault path that could not restore says so).
  if (sim.sem->workingDistance() != r.working_distance && !(fault && !r.restored))
    c->note(&c->silent_working_distance, tag + ": " + r.summary());
  checkStageStopped(sim, c, tag);
  *sim_time = sim.clock->now();
}

// A controller that dies: a few velocity commands at random intervals (some shorter, some longer than the
// command timeout), then nothing. The stage must be at rest from the last command's expiry plus the ramp down
// on, and must have moved at most |v| (timeout + ramp) since that command (translation only, so that the
// bound is the pivot's path).
void abandonedEpisode(std::mt19937_64& rng, Counts* c, const std::string& tag, double* sim_time) {
  auto clock = std::make_shared<SimulatedClock>(0.0);
  SimulatedStage stage(clock);
  std::uniform_real_distribution<double> u(0, 1);
  const StageLimits& l = stage.limits();
  const double timeout = 0.02 + 0.98 * u(rng);
  if (!stage.setCommandTimeout(timeout)) throw Error("setCommandTimeout refused");
  const bool translate_only = rng() & 1u;
  Eigen::Vector3d v = Eigen::Vector3d::Zero(), w = Eigen::Vector3d::Zero();
  double v_before = 0;  // speed of the command before the last: the last one may start by slowing from it
  for (int k = 0, n = 1 + static_cast<int>(rng() % 5); k < n; ++k) {
    v_before = v.norm();
    // One draw per statement: the order of a call's arguments is unspecified, and the episodes must not
    // depend on the compiler.
    v = centredDraw(u, rng).normalized();
    v *= 200e-6 * u(rng);
    if (!translate_only) w = centredDraw(u, rng) * 0.05;
    vpColVector twist(6);
    for (int i = 0; i < 3; ++i) twist[i] = v[i], twist[3 + i] = w[i];
    vpColVector applied(6);
    if (!stage.setVelocity(twist, TwistFrame::kBase, &applied)) throw Error("setVelocity refused");
    for (int i = 0; i < 3; ++i) v[i] = applied[i], w[i] = applied[3 + i];
    if (k + 1 < n) clock->advance(timeout * 1.5 * u(rng));
  }
  const double t_last = clock->now();
  const vpHomogeneousMatrix at_last = stage.platformPoseAt(t_last);
  const double ramp = std::max(std::max(v.norm(), v_before) / l.max_linear_acceleration,
                               w.norm() / l.max_angular_acceleration);
  // One substep of slack: the simulated expiry falls on a substep boundary.
  const double t_rest = t_last + timeout + ramp + SimulatedStageOptions{}.velocity_substep;
  clock->advance(t_rest - t_last);
  const vpHomogeneousMatrix at_rest = stage.platformPoseAt(clock->now());
  clock->advance(0.2 + 2 * u(rng));
  const vpHomogeneousMatrix later = stage.platformPoseAt(clock->now());
  double moved_after = 0, travel = 0;
  for (unsigned i = 0; i < 3; ++i) {
    for (unsigned j = 0; j < 4; ++j)
      moved_after = std::max(moved_after, std::abs(later[i][j] - at_rest[i][j]));
    travel += std::pow(at_rest[i][3] - at_last[i][3], 2);
  }
  travel = std::sqrt(travel);
  // From the last command on the pivot moves at most at the faster of the two last speeds, for the timeout
  // (to the substep that ends it) and the ramp down.
  const double bound =
      std::max(v.norm(), v_before) * (timeout + ramp + SimulatedStageOptions{}.velocity_substep) +
      2 * l.linear_resolution;
  if (moved_after > 0 || stage.moveStatus() != MoveStatus::kStopped)
    c->note(&c->watchdog_late,
            tag + ": still moving " + std::to_string(t_rest - t_last) + " s after the last command");
  else if (translate_only && travel > bound)
    c->note(&c->watchdog_late, tag + ": travelled " + std::to_string(travel) +
                                   " m after the last command, bound " + std::to_string(bound));
  *sim_time = clock->now();
}

TEST(FaultSoak, RandomEpisodesBreakNoRule) {
  const int episodes = envInt("SEMVS_SOAK_EPISODES", kDefaultEpisodes);
  const int seed = envInt("SEMVS_SOAK_SEED", 1);
  const Scene base = baseScene();
  const std::shared_ptr<const SampleTexture> texture =
      loadRasterTexture(base.sample.texture, base.sample.texture_pixel_size);
  std::mt19937_64 rng(static_cast<uint64_t>(seed));
  Counts c;
  const auto wall0 = std::chrono::steady_clock::now();
  // An episode that never returns would block the run: a watchdog names it and aborts (a hang) after
  // four times the wall-clock bound; slower episodes that do return are counted below.
  std::atomic<int> current{-1};
  std::atomic<double> started{0};
  std::atomic<bool> done{false};
  std::thread watchdog([&] {
    while (!done) {
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
      const double now = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
      if (current >= 0 && now - started > 4 * kWallBound) {
        std::fprintf(stderr, "hang: episode %d has run for %.0f s\n", current.load(), now - started);
        std::abort();
      }
    }
  });
  for (int e = 0; e < episodes; ++e) {
    const int kind = e % kKindCount;
    const std::string tag = "episode " + std::to_string(e) + " (" + kKinds[kind] + ")";
    ++c.runs[kKinds[kind]];
    std::mt19937_64 episode_rng(rng());
    const auto t0 = std::chrono::steady_clock::now();
    started = std::chrono::duration<double>(t0 - wall0).count();
    current = e;
    double sim_time = 0;
    try {
      if (kind == 0)
        servoEpisode(base, texture, episode_rng, &c, tag, &sim_time);
      else if (kind == 6)
        abandonedEpisode(episode_rng, &c, tag, &sim_time);
      else
        autofocusEpisode(kind, base, texture, episode_rng, &c, tag, &sim_time);
    } catch (const std::exception& ex) {
      c.note(&c.exceptions, tag + ": " + ex.what());
    }
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (wall > kWallBound || sim_time > kSimBound) c.note(&c.hangs, tag + ": " + std::to_string(wall) + " s");
    // A long run says how far it got, with the counts so far.
    if ((e + 1) % 500 == 0 && e + 1 < episodes) {
      std::fprintf(stderr,
                   "%d episodes: %d limit, %d untyped, %d exceptions, %d NaN, %d hangs, %d moving, %d wd, %d "
                   "watchdog\n",
                   e + 1, c.limit_violations, c.untyped_stops, c.exceptions, c.nan_commands, c.hangs,
                   c.left_moving, c.silent_working_distance, c.watchdog_late);
    }
  }
  done = true;
  watchdog.join();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  for (const auto& [k, n] : c.runs) std::printf("runs %-12s %d\n", k.c_str(), n);
  for (const auto& [k, n] : c.stops) std::printf("stop %-40s %d\n", k.c_str(), n);
  for (const std::string& n : c.notes) std::printf("note: %s\n", n.c_str());
  std::printf("stage-limit violations: %d\n", c.limit_violations);
  std::printf("untyped stops: %d\n", c.untyped_stops);
  std::printf("escaped exceptions: %d\n", c.exceptions);
  std::printf("NaN commands: %d\n", c.nan_commands);
  std::printf("hangs: %d\n", c.hangs);
  std::printf("stage left moving: %d\n", c.left_moving);
  std::printf("working distance left silently: %d\n", c.silent_working_distance);
  std::printf("abandoned commands not stopped by the watchdog in time: %d\n", c.watchdog_late);
  std::printf("%d episodes (seed %d) in %.1f s: %.2f episodes/s\n", episodes, seed, wall, episodes / wall);
  EXPECT_EQ(c.limit_violations, 0);
  EXPECT_EQ(c.untyped_stops, 0);
  EXPECT_EQ(c.exceptions, 0);
  EXPECT_EQ(c.nan_commands, 0);
  EXPECT_EQ(c.hangs, 0);
  EXPECT_EQ(c.left_moving, 0);
  EXPECT_EQ(c.silent_working_distance, 0);
  EXPECT_EQ(c.watchdog_late, 0);
}

}  // namespace
}  // namespace semvs
