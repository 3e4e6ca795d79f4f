// Faults on the simulated SEM in the middle of a run: a frame timeout and a refused working-distance setting
// each end every method cleanly, with the last good working distance (that of the last frame scanned) set
// back and the reason reported.
#include "semvs/autofocus/dynamic_autofocus.hpp"
#include "semvs/autofocus/fit_autofocus.hpp"
#include "semvs/autofocus/golden_autofocus.hpp"
#include "semvs/autofocus/servo_autofocus.hpp"
#include "semvs/autofocus/sweep_autofocus.hpp"

#include "sim_fixture.hpp"

#include <gtest/gtest.h>

#include <functional>

namespace semvs {
namespace {

// Forwards to the simulated SEM and arms `fault` on it once `after` frames have been scanned; records the
// working distance of the last frame scanned.
class FaultAfter : public Microscope {
 public:
  FaultAfter(SimulatedSem& sem, SemFault fault, int after) : sem_(sem), fault_(fault), after_(after) {}
  Status acquire(Frame* frame) override {
    const Status s = sem_.acquire(frame);
    if (s) {
      last_good = frame->working_distance;
      if (++frames == after_) sem_.injectFault(fault_, 1);
    }
    return s;
  }
  double workingDistance() const override { return sem_.workingDistance(); }
  Status setWorkingDistance(double m) override {
    const Status s = sem_.setWorkingDistance(m);
    if (!s) ++refused;
    return s;
  }
  double magnification() const override { return sem_.magnification(); }
  Status setMagnification(double m) override { return sem_.setMagnification(m); }
  int scanSpeed() const override { return sem_.scanSpeed(); }
  Status setScanSpeed(int s) override { return sem_.setScanSpeed(s); }
  double frameTime() const override { return sem_.frameTime(); }
  double pixelSizeX() const override { return sem_.pixelSizeX(); }
  double pixelSizeY() const override { return sem_.pixelSizeY(); }
  unsigned width() const override { return sem_.width(); }
  unsigned height() const override { return sem_.height(); }
  const MicroscopeLimits& limits() const override { return sem_.limits(); }

  int frames = 0, refused = 0;
  double last_good = 0;

 private:
  SimulatedSem& sem_;
  SemFault fault_;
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

void checkFault(SemFault fault, AutofocusStop expected) {
  for (const Case& c : kMethods) {
    SCOPED_TRACE(c.name);
    Simulation sim = makeSimulation(test::autofocusScene(1000));
    const double dof = sim.scene.sem.depthOfField();
    ASSERT_TRUE(sim.sem->setWorkingDistance(sim.sem->workingDistance() + 3 * dof));
    FaultAfter scope(*sim.sem, fault, 4);
    const AutofocusResult r = c.run(scope, dof);
    EXPECT_EQ(r.stop, expected) << r.summary();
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

}  // namespace
}  // namespace semvs
