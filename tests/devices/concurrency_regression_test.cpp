// The devices' thread contract (docs/stage.md, docs/microscope.md): while a loop runs the simulated SmarPod
// and SEM on one thread, a second thread (a GUI) polls the pose, the move status and the working distance.
// Nothing may crash, and what the poller sees must be consistent: poses inside the limits and finite, a
// clock that never goes back, and pose changes that the stage's speed limits allow between two polls.
// Run under ThreadSanitizer too (ctest -R Concurrency in a -fsanitize=thread build).
#include "semvs/autofocus/dynamic_autofocus.hpp"
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/sample_motion.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <functional>
#include <mutex>
#include <string>
#include <thread>

namespace semvs {
namespace {

// Polls the stage and the SEM from its own thread until stopped, and checks every sample. Counts only:
// the checks are asserted on the test's thread.
class Poller {
 public:
  Poller(std::shared_ptr<Clock> clock, std::shared_ptr<Stage> stage, std::shared_ptr<Microscope> sem)
      : clock_(std::move(clock)), stage_(std::move(stage)), sem_(std::move(sem)) {
    thread_ = std::thread([this] { loop(); });
  }
  ~Poller() { stop(); }
  void stop() {
    done_ = true;
    if (thread_.joinable()) thread_.join();
  }

  int polls() const { return polls_; }
  int badStatus() const { return bad_status_; }
  int outsideLimits() const { return outside_limits_; }
  int clockBackwards() const { return clock_backwards_; }
  int tooFast() const { return too_fast_; }
  int badWorkingDistance() const { return bad_wd_; }
  const std::string& firstProblem() const { return first_problem_; }

 private:
  void note(std::atomic<int>* counter, const std::string& what) {
    if (++problems_ == 1) first_problem_ = what;
    ++*counter;
  }

  void loop() {
    const StageLimits& l = stage_->limits();
    const MicroscopeLimits& ml = sem_->limits();
    double last_t = -1;
    StagePose last;
    bool have_last = false;
    while (!done_) {
      const double t0 = clock_->now();
      StagePose p;
      const Status s = stage_->getPose(&p);
      const MoveStatus m = stage_->moveStatus();
      const double wd = sem_->workingDistance();
      const double t1 = clock_->now();
      ++polls_;
      if (t0 < last_t || t1 < t0) note(&clock_backwards_, "clock went back");
      if (!s) note(&bad_status_, "getPose: " + s.toString());
      bool finite = true;
      for (double a : p.toArray()) finite = finite && std::isfinite(a);
      if (!finite || !l.contains(p)) note(&outside_limits_, "pose " + p.toString());
      if (m != MoveStatus::kStopped && m != MoveStatus::kMoving && m != MoveStatus::kHolding &&
          m != MoveStatus::kVelocityControl && m != MoveStatus::kReferencing)
        note(&bad_status_, "moveStatus out of range");
      if (!(std::isfinite(wd) && wd >= ml.working_distance_min && wd <= ml.working_distance_max))
        note(&bad_wd_, "working distance " + std::to_string(wd));
      if (have_last) {
        // Each coordinate moves at most at its speed limit (moves and velocity control alike), plus the
        // resolution of the two readings.
        const double dt = t1 - last_t;
        const auto a = p.toArray(), b = last.toArray();
        for (int i = 0; i < 6; ++i) {
          const double vmax = i < 3 ? l.max_linear_speed : rad2deg(l.max_angular_speed);
          const double res = i < 3 ? 2 * l.linear_resolution : rad2deg(2 * l.angular_resolution);
          if (std::abs(a[i] - b[i]) > vmax * dt + res)
            note(&too_fast_, "coordinate " + std::to_string(i) + " moved " + std::to_string(a[i] - b[i]) +
                                 " in " + std::to_string(dt) + " s");
        }
      }
      last = p, have_last = true, last_t = t0;
      std::this_thread::yield();
    }
  }

  std::shared_ptr<Clock> clock_;
  std::shared_ptr<Stage> stage_;
  std::shared_ptr<Microscope> sem_;
  std::atomic<bool> done_{false};
  std::atomic<int> polls_{0}, problems_{0}, bad_status_{0}, outside_limits_{0}, clock_backwards_{0},
      too_fast_{0}, bad_wd_{0};
  std::string first_problem_;  // written by the poller before the first counter, read after join()
  std::thread thread_;
};

void expectConsistent(Poller& poller) {
  poller.stop();
  std::printf("poller: %d polls\n", poller.polls());
  EXPECT_GT(poller.polls(), 10);
  EXPECT_EQ(poller.badStatus(), 0) << poller.firstProblem();
  EXPECT_EQ(poller.outsideLimits(), 0) << poller.firstProblem();
  EXPECT_EQ(poller.clockBackwards(), 0) << poller.firstProblem();
  EXPECT_EQ(poller.tooFast(), 0) << poller.firstProblem();
  EXPECT_EQ(poller.badWorkingDistance(), 0) << poller.firstProblem();
}

Scene defaultScene() {
  return loadScene(test::dataPath("scenes/default.yaml"));
}

TEST(ConcurrencyRegression, PollingThePoseDuringAServoRunIsSafeAndConsistent) {
  Scene scene = defaultScene();
  scene.stage.initial_pose = scene.stage.desired_pose;
  Simulation sim = makeSimulation(scene);
  HybridServoOptions options;
  options.max_iterations = 40;
  DesiredView desired;
  ASSERT_TRUE(acquireDesired(*sim.sem, options, 2, sim.sampleInSem(sim.clock->now()), &desired));
  // A start off in x, y, z and rz: registration moves and velocity control both run while the GUI polls.
  StagePose start = scene.stage.desired_pose;
  start.x += 20e-6, start.y -= 15e-6, start.z += 30e-6, start.rz_deg += 3;
  ASSERT_TRUE(sim.stage->move(start));
  const CameraModel cam = sim.sem->parallelCamera();
  HybridServo servo(*sim.sem, *sim.stage, sim.cMf, cam, beamModelFromSettings(scene.sem), options);
  servo.setDesired(desired);
  Poller poller(sim.clock, sim.stage, sim.sem);
  const ServoSummary summary = servo.run();
  std::printf("servo: %s\n", summary.toString().c_str());
  EXPECT_GE(summary.iterations, 5) << summary.toString();
  expectConsistent(poller);
}

TEST(ConcurrencyRegression, PollingDuringAnAutofocusRunOnAMovingSampleIsSafeAndConsistent) {
  Scene scene = defaultScene();
  scene.stage.initial_pose = {};
  Simulation sim = makeSimulation(scene);
  MovingSampleMicroscope microscope(*sim.sem, *sim.stage,
                                    parseSampleMotion("sine:axis=z,max_speed=20e-6,period=4"), sim.clock);
  DynamicAutofocusOptions options = improvedOptions();
  options.scale.depth_of_field = scene.sem.depthOfField();
  DynamicRunOptions run;
  run.frames = 30;
  Poller poller(sim.clock, sim.stage, sim.sem);
  const DynamicResult r = runDynamicAutofocus(microscope, options, run);
  EXPECT_EQ(r.summary.stop, AutofocusStop::kFinished) << r.summary.summary();
  EXPECT_EQ(r.summary.frames_used, run.frames);
  expectConsistent(poller);
}

// --- stop() from another thread (docs/stage.md, "Threads") ----------------------------------------------

// Runs `f` on a thread of its own and waits for it: a stop() "from another thread" at a chosen moment.
void onAnotherThread(const std::function<void()>& f) {
  std::thread t(f);
  t.join();
}

// A clock for the stage only: the first sleep after arm() (a blocking move's wait) runs half its time, then
// the armed action on another thread, then the rest, so the action lands in the middle of the wait.
class MidSleepClock : public Clock {
 public:
  explicit MidSleepClock(std::shared_ptr<Clock> inner) : inner_(std::move(inner)) {}
  double now() const override { return inner_->now(); }
  void sleepFor(double dt) override {
    std::function<void()> action;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      action.swap(action_);
    }
    if (!action || !(dt > 0)) return inner_->sleepFor(dt);
    inner_->sleepFor(0.5 * dt);
    onAnotherThread(action);
    inner_->sleepFor(0.5 * dt);
  }
  void arm(std::function<void()> action) {
    std::lock_guard<std::mutex> lock(mutex_);
    action_ = std::move(action);
  }

 private:
  std::shared_ptr<Clock> inner_;
  std::mutex mutex_;
  std::function<void()> action_;
};

// Forwards to the stage and records its motion commands after the first stop() from a thread other than
// the loop's: how many were tried and how many the stage accepted. stopNow() is that stop, and remembers the
// pose right after it.
class CommandLog : public Stage {
 public:
  explicit CommandLog(Stage& inner) : inner_(inner) {}

  bool isReferenced() const override { return inner_.isReferenced(); }
  Status reference() override {
    return note([&] { return inner_.reference(); });
  }
  Status getPose(StagePose* pose) override { return inner_.getPose(pose); }
  Status move(const StagePose& target, const MoveOptions& options) override {
    return note([&] { return inner_.move(target, options); });
  }
  Status setVelocity(const vpColVector& twist, TwistFrame frame, vpColVector* applied) override {
    return note([&] { return inner_.setVelocity(twist, frame, applied); });
  }
  Status stop() override { return inner_.stop(); }
  Status setCommandTimeout(double seconds) override { return inner_.setCommandTimeout(seconds); }
  double commandTimeout() const override { return inner_.commandTimeout(); }
  Eigen::Vector3d pivot() const override { return inner_.pivot(); }
  PivotMode pivotMode() const override { return inner_.pivotMode(); }
  Status setPivot(const Eigen::Vector3d& pivot, PivotMode mode) override {
    return inner_.setPivot(pivot, mode);
  }
  bool isPoseReachable(const StagePose& pose) const override { return inner_.isPoseReachable(pose); }
  MoveStatus moveStatus() override { return inner_.moveStatus(); }
  const StageLimits& limits() const override { return inner_.limits(); }

  // The operator's stop, from another thread; must not run on the loop's thread.
  void stopNow() {
    onAnotherThread([this] {
      stop_status_ = inner_.stop();
      inner_.getPose(&pose_after_stop_);
      stopped_ = true;
    });
  }
  bool stopped() const { return stopped_; }
  const Status& stopStatus() const { return stop_status_; }
  const StagePose& poseAfterStop() const { return pose_after_stop_; }
  int triedAfterStop() const { return tried_after_stop_; }
  int acceptedAfterStop() const { return accepted_after_stop_; }

 private:
  // A command counts as after the stop if it was given after it (a blocking move the stop cuts short was
  // given before).
  Status note(const std::function<Status()>& send) {
    const bool after = stopped_;
    const Status s = send();
    if (after) {
      ++tried_after_stop_;
      if (s) ++accepted_after_stop_;
    }
    return s;
  }

  Stage& inner_;
  std::atomic<bool> stopped_{false};
  Status stop_status_;
  StagePose pose_after_stop_;
  int tried_after_stop_ = 0, accepted_after_stop_ = 0;
};

void expectSamePose(const StagePose& a, const StagePose& b) {
  const auto x = a.toArray(), y = b.toArray();
  for (int i = 0; i < 6; ++i)
    EXPECT_EQ(x[i], y[i]) << "coordinate " << i << ": " << a.toString() << " vs " << b.toString();
}

// The default scene's simulation, but with the stage on a MidSleepClock (the SEM on the plain clock).
struct MidSleepSimulation {
  std::shared_ptr<SimulatedClock> clock = std::make_shared<SimulatedClock>(0.0);
  std::shared_ptr<MidSleepClock> stage_clock = std::make_shared<MidSleepClock>(clock);
  std::shared_ptr<SimulatedStage> stage;
  std::shared_ptr<SimulatedSem> sem;
  vpHomogeneousMatrix cMf;

  explicit MidSleepSimulation(const Scene& scene) {
    SimulatedStageOptions options;
    options.initial_pose = scene.stage.initial_pose;
    stage = std::make_shared<SimulatedStage>(stage_clock, options);
    cMf = semFromStageBase(scene.sem.working_distance);
    const vpHomogeneousMatrix M = cMf;
    std::shared_ptr<SimulatedStage> s = stage;
    sem = std::make_shared<SimulatedSem>(
        scene.sem, loadRasterTexture(scene.sample.texture, scene.sample.texture_pixel_size), clock,
        [M, s](double t) { return M * s->platformPoseAt(t); });
  }
};

TEST(ConcurrencyRegression, StopFromAnotherThreadEndsABlockingMoveWithStopped) {
  auto clock = std::make_shared<SimulatedClock>(0.0);
  auto stage_clock = std::make_shared<MidSleepClock>(clock);
  SimulatedStage stage(stage_clock);
  CommandLog log(stage);
  stage_clock->arm([&log] { log.stopNow(); });
  const Status s = log.move(StagePose{1e-3, 0, 0, 0, 0, 0}, MoveOptions{});
  ASSERT_TRUE(log.stopped());
  EXPECT_TRUE(log.stopStatus()) << log.stopStatus().toString();
  EXPECT_EQ(s.code(), StatusCode::kStopped) << s.toString();
  EXPECT_EQ(stage.moveStatus(), MoveStatus::kStopped);
  // Stopped where the stop found it, half-way in time: neither at the start nor at the target.
  StagePose end;
  ASSERT_TRUE(stage.getPose(&end));
  expectSamePose(end, log.poseAfterStop());
  EXPECT_GT(end.x, 1e-4);
  EXPECT_LT(end.x, 0.9e-3);
  // Reported once: the loop's next command is its own again.
  EXPECT_TRUE(log.move(StagePose{}, MoveOptions{}));
}

TEST(ConcurrencyRegression, StopFromAnotherThreadDuringAServoRegistrationMoveEndsTheRunStopped) {
  Scene scene = defaultScene();
  scene.stage.initial_pose = scene.stage.desired_pose;
  MidSleepSimulation sim(scene);
  HybridServoOptions options;
  options.max_iterations = 40;
  DesiredView desired;
  ASSERT_TRUE(
      acquireDesired(*sim.sem, options, 2, sim.cMf * sim.stage->platformPoseAt(sim.clock->now()), &desired));
  StagePose start = scene.stage.desired_pose;
  start.x += 20e-6, start.y -= 15e-6, start.rz_deg += 3;  // far enough for a registration move
  ASSERT_TRUE(sim.stage->move(start));
  CommandLog log(*sim.stage);
  sim.stage_clock->arm([&log] { log.stopNow(); });  // the registration move's wait
  const CameraModel cam = sim.sem->parallelCamera();
  HybridServo servo(*sim.sem, log, sim.cMf, cam, beamModelFromSettings(scene.sem), options);
  servo.setDesired(desired);
  const ServoSummary summary = servo.run();
  ASSERT_TRUE(log.stopped()) << "no blocking stage call during the run: " << summary.toString();
  EXPECT_EQ(summary.stop_reason, StopReason::kStopped) << summary.toString();
  EXPECT_EQ(summary.registration_moves, 0) << summary.toString();
  EXPECT_EQ(log.triedAfterStop(), 0);
  EXPECT_EQ(sim.stage->moveStatus(), MoveStatus::kStopped);
  StagePose end;
  ASSERT_TRUE(sim.stage->getPose(&end));
  expectSamePose(end, log.poseAfterStop());
}

TEST(ConcurrencyRegression, StopFromAnotherThreadDuringServoVelocityControlEndsTheRunStopped) {
  Scene scene = defaultScene();
  scene.stage.initial_pose = scene.stage.desired_pose;
  Simulation sim = makeSimulation(scene);
  HybridServoOptions options;
  options.max_iterations = 60;
  options.coarse_registration = false;
  DesiredView desired;
  ASSERT_TRUE(acquireDesired(*sim.sem, options, 2, sim.sampleInSem(sim.clock->now()), &desired));
  StagePose start = scene.stage.desired_pose;
  start.x += 4e-6, start.y -= 3e-6, start.z += 20e-6;
  ASSERT_TRUE(sim.stage->move(start));
  CommandLog log(*sim.stage);
  const CameraModel cam = sim.sem->parallelCamera();
  HybridServo servo(*sim.sem, log, sim.cMf, cam, beamModelFromSettings(scene.sem), options);
  servo.setDesired(desired);
  // After the 6th command the stage moves under velocity control; the operator stops it.
  const ServoSummary summary = servo.run([&log](const ServoIteration& it) {
    if (it.iteration == 6 && it.phase != "register") log.stopNow();
  });
  ASSERT_TRUE(log.stopped()) << summary.toString();
  EXPECT_EQ(summary.stop_reason, StopReason::kStopped) << summary.toString();
  EXPECT_EQ(summary.iterations, 7) << summary.toString();  // the loop ends at its next command
  EXPECT_EQ(log.acceptedAfterStop(), 0);
  EXPECT_LE(log.triedAfterStop(), 1);  // that command, refused: nothing was sent
  EXPECT_EQ(sim.stage->moveStatus(), MoveStatus::kStopped);
  StagePose end;
  ASSERT_TRUE(sim.stage->getPose(&end));
  expectSamePose(end, log.poseAfterStop());
}

TEST(ConcurrencyRegression, StopFromAnotherThreadDuringAMovingSampleAutofocusEndsTheRunStopped) {
  Scene scene = defaultScene();
  scene.stage.initial_pose = {};
  Simulation sim = makeSimulation(scene);
  CommandLog log(*sim.stage);
  MovingSampleMicroscope microscope(*sim.sem, log, parseSampleMotion("sine:axis=z,max_speed=20e-6,period=4"),
                                    sim.clock);
  DynamicAutofocusOptions options = improvedOptions();
  options.scale.depth_of_field = scene.sem.depthOfField();
  DynamicRunOptions run;
  run.frames = 30;
  const DynamicResult r =
      runDynamicAutofocus(microscope, options, run, [&log](const Frame&, const FocusSample& s) {
        if (s.frame == 9) log.stopNow();
      });
  ASSERT_TRUE(log.stopped());
  EXPECT_EQ(r.summary.stop, AutofocusStop::kStopped) << r.summary.summary();
  EXPECT_EQ(r.summary.status.code(), StatusCode::kStopped) << r.summary.summary();
  EXPECT_EQ(r.summary.frames_used, 10) << r.summary.summary();
  EXPECT_EQ(log.acceptedAfterStop(), 0);
  EXPECT_LE(log.triedAfterStop(), 1);
  EXPECT_EQ(sim.stage->moveStatus(), MoveStatus::kStopped);
  StagePose end;
  ASSERT_TRUE(sim.stage->getPose(&end));
  expectSamePose(end, log.poseAfterStop());
  // The wrapper sends nothing more after a stop on request.
  Frame frame;
  EXPECT_EQ(microscope.acquire(&frame).code(), StatusCode::kStopped);
  EXPECT_EQ(log.acceptedAfterStop(), 0);
}

}  // namespace
}  // namespace semvs
