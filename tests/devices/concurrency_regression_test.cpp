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
  const PhotometricCamera cam{scene.sem.pxPerMetre(), scene.sem.pyPerMetre(), sim.sem->u0(), sim.sem->v0()};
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

}  // namespace
}  // namespace semvs
