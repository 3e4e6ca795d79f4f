// Faults on the simulated SEM and stage in the middle of a run: a frame timeout, a refused working-distance
// setting, blank or saturated frames in a row and a stage timeout on a moving sample each end every method
// cleanly, with the last good working distance (that of the last frame measured) set back and the typed
// reason reported; a single blank or saturated frame is scanned again and never measured.
#include "semvs/autofocus/dynamic_autofocus.hpp"
#include "semvs/autofocus/fit_autofocus.hpp"
#include "semvs/autofocus/golden_autofocus.hpp"
#include "semvs/autofocus/servo_autofocus.hpp"
#include "semvs/autofocus/sweep_autofocus.hpp"

#include "semvs/devices/sample_motion.hpp"

#include "semvs/devices/forwarding_microscope.hpp"
#include "sim_fixture.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>
#include <string>
#include <utility>

namespace semvs {
namespace {

// Forwards to a microscope and calls `arm` once `after` frames have been scanned (a fault injected on the
// simulated SEM or stage); records the working distance of the last frame scanned and the timestamp of the
// frame scanned right after arming.
class FaultAfter : public ForwardingMicroscope {
 public:
  FaultAfter(Microscope& inner, std::function<void()> arm, int after)
      : ForwardingMicroscope(inner), arm_(std::move(arm)), after_(after) {}
  FaultAfter(SimulatedSem& sem, SemFault fault, int after, int count = 1)
      : FaultAfter(
            sem, [&sem, fault, count] { sem.injectFault(fault, count); }, after) {}
  Status acquire(Frame* frame) override {
    const Status s = inner_.acquire(frame);
    if (s) {
      ++frames;
      if (frames == after_ + 1) first_after_fault = frame->timestamp;
      if (frames <= after_) last_good = frame->working_distance;
      if (frames == after_) arm_();
    }
    return s;
  }
  Status setWorkingDistance(double m) override {
    const Status s = inner_.setWorkingDistance(m);
    if (!s) ++refused;
    return s;
  }

  int frames = 0, refused = 0;
  double last_good = 0;
  double first_after_fault = -1;  // timestamp of the frame scanned right after the fault was armed

 private:
  std::function<void()> arm_;
  int after_;
};

using Method = std::function<AutofocusResult(Microscope&, double dof)>;

struct Case {
  const char* name;
  Method run;
};

const Case kMethods[] = {
    {"sweep", [](Microscope& m, double) { return sweepAutofocus(m); }},
    {"golden",
     [](Microscope& m, double dof) {
       GoldenOptions o;
       o.scale.depth_of_field = dof;
       return goldenAutofocus(m, o);
     }},
    {"fit",
     [](Microscope& m, double dof) {
       FitOptions o;
       o.scale.depth_of_field = dof;
       return fitAutofocus(m, o);
     }},
    {"servo",
     [](Microscope& m, double dof) {
       ServoOptions o;
       o.scale.depth_of_field = dof;
       return servoAutofocus(m, o);
     }},
    {"dynamic",
     [](Microscope& m, double dof) {
       DynamicAutofocusOptions o = improvedOptions();
       o.scale.depth_of_field = dof;
       DynamicRunOptions r;
       r.frames = 40;
       return runDynamicAutofocus(m, o, r).summary;
     }},
};

void checkFault(SemFault fault, AutofocusStop expected, int count = 1, int expected_lost = 0) {
  for (const Case& c : kMethods) {
    SCOPED_TRACE(c.name);
    Simulation sim = makeSimulation(test::autofocusScene(1000));
    const double dof = sim.scene.sem.depthOfField();
    ASSERT_TRUE(sim.sem->setWorkingDistance(sim.sem->workingDistance() + 3 * dof));
    FaultAfter scope(*sim.sem, fault, 4, count);
    const AutofocusResult r = c.run(scope, dof);
    std::printf("%-8s %s\n", c.name, r.summary().c_str());
    EXPECT_EQ(r.stop, expected) << r.summary();
    EXPECT_EQ(r.lost_frames, expected_lost) << r.summary();
    EXPECT_FALSE(r.converged);
    EXPECT_FALSE(r.status.isOk());
    EXPECT_EQ(r.frames_used, 4);
    EXPECT_TRUE(r.restored) << r.summary();
    EXPECT_DOUBLE_EQ(sim.sem->workingDistance(), scope.last_good);
    EXPECT_DOUBLE_EQ(r.working_distance, scope.last_good);
    EXPECT_EQ(static_cast<int>(r.trace.size()), 4);
  }
}

TEST(AutofocusFaults, FrameTimeoutEndsCleanlyWithLastGoodWorkingDistance) {
  checkFault(SemFault::kFrameTimeout, AutofocusStop::kFrameTimeout);
}

TEST(AutofocusFaults, RefusedSettingEndsCleanlyWithLastGoodWorkingDistance) {
  checkFault(SemFault::kSetRefused, AutofocusStop::kSetFailed);
}

TEST(AutofocusFaults, BlankFramesInARowEndWithLostTextureAndLastGoodWorkingDistance) {
  // The first frame and both re-acquisitions blank: no measurement is possible, the run stops.
  checkFault(SemFault::kBlankFrame, AutofocusStop::kLostTexture, 100, 3);
}

TEST(AutofocusFaults, SaturatedFramesInARowEndWithLostTextureAndLastGoodWorkingDistance) {
  checkFault(SemFault::kSaturatedFrame, AutofocusStop::kLostTexture, 100, 3);
}

// One blank or saturated frame in the middle of a run: scanned again, never measured, the run goes on. The
// static methods start 3 DOF out; the dynamic one, which tracks a sample it starts in soft focus on (and
// refuses, kNoFocusSignal, a start whose frames show no curvature within +-3 DOF), 0.3 DOF out.
void checkSingleLostFrame(SemFault fault) {
  for (const Case& c : kMethods) {
    SCOPED_TRACE(c.name);
    Simulation sim = makeSimulation(test::autofocusScene(1000));
    const double dof = sim.scene.sem.depthOfField();
    const double start = std::string(c.name) == "dynamic" ? 0.3 : 3.0;
    ASSERT_TRUE(sim.sem->setWorkingDistance(sim.sem->workingDistance() + start * dof));
    FaultAfter scope(*sim.sem, fault, 4);
    const AutofocusResult r = c.run(scope, dof);
    const double error = sim.sem->focusError(sim.clock->now());
    std::printf("%-8s %s, focus error %.2f DOF\n", c.name, r.summary().c_str(), error / dof);
    ASSERT_GT(scope.first_after_fault, 0) << "the run ended before the lost frame";
    EXPECT_TRUE(r.status.isOk()) << r.summary();
    EXPECT_EQ(r.lost_frames, 1) << r.summary();
    for (const FocusSample& f : r.trace)
      EXPECT_NE(f.timestamp, scope.first_after_fault) << "frame " << f.frame << " is the lost frame";
    EXPECT_EQ(scope.frames, r.frames_used + 1) << "every frame but the lost one measured";
    // The methods that converge from 3 DOF out end in focus despite the lost frame (the sweep's coarse pass
    // does not claim that).
    const std::string name = c.name;
    if (name == "golden" || name == "fit" || name == "servo") {
      EXPECT_TRUE(r.converged) << r.summary();
      EXPECT_LT(std::abs(error), 0.5 * dof);
    }
  }
}

TEST(AutofocusFaults, SingleBlankFrameIsScannedAgainNotMeasured) {
  checkSingleLostFrame(SemFault::kBlankFrame);
}

TEST(AutofocusFaults, SingleSaturatedFrameIsScannedAgainNotMeasured) {
  checkSingleLostFrame(SemFault::kSaturatedFrame);
}

TEST(AutofocusFaults, StageTimeoutOnAMovingSampleIsAStageFaultAndStopsTheStage) {
  for (const Case& c : kMethods) {
    SCOPED_TRACE(c.name);
    Simulation sim = makeSimulation(test::autofocusScene(1000));
    const double dof = sim.scene.sem.depthOfField();
    ASSERT_TRUE(sim.sem->setWorkingDistance(sim.sem->workingDistance() + 3 * dof));
    FaultAfter scope(
        *sim.sem, [&sim] { sim.stage->injectFault(StageFault::kTimeout); }, 4);
    const SampleMotion motion = parseSampleMotion("sine:axis=z,max_speed=10e-6,period=20");
    MovingSampleMicroscope moving(scope, *sim.stage, motion, sim.clock);
    const AutofocusResult r = c.run(moving, dof);
    std::printf("%-8s %s\n", c.name, r.summary().c_str());
    EXPECT_EQ(r.stop, AutofocusStop::kStageFault) << r.summary();
    EXPECT_EQ(r.status.code(), StatusCode::kTimeout) << "the stage's own status";
    EXPECT_EQ(r.status.message(), moving.stageStatus().message());
    EXPECT_FALSE(r.converged);
    EXPECT_EQ(r.frames_used, 4);
    EXPECT_TRUE(r.restored) << r.summary();
    EXPECT_DOUBLE_EQ(sim.sem->workingDistance(), scope.last_good);
    // Stopped: the stage says so and its true pose stays put while the clock runs on.
    EXPECT_EQ(sim.stage->moveStatus(), MoveStatus::kStopped);
    const vpHomogeneousMatrix before = sim.stage->platformPoseAt(sim.clock->now());
    sim.clock->advance(1.0);
    const vpHomogeneousMatrix later = sim.stage->platformPoseAt(sim.clock->now());
    for (unsigned i = 0; i < 3; ++i)
      for (unsigned j = 0; j < 4; ++j)
        EXPECT_EQ(later[i][j], before[i][j]) << "FMp[" << i << "][" << j << "]";
  }
}

}  // namespace
}  // namespace semvs
