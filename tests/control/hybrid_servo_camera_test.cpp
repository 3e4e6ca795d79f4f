// The servo takes the library's camera model: a perspective or invalid camera is refused when the servo is
// built, and a camera of another image size than the desired frames when the desired view is set.
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"

#include "test_support.hpp"

#include <gtest/gtest.h>

#include <string>

namespace semvs {
namespace {

class HybridServoCamera : public ::testing::Test {
 protected:
  void SetUp() override {
    scene = loadScene(test::dataPath("scenes/default.yaml"));
    scene.stage.initial_pose = scene.stage.desired_pose;
    sim = makeSimulation(scene);
  }
  Scene scene;
  Simulation sim;
};

TEST_F(HybridServoCamera, TheSimulatorsParallelCameraIsItsRenderersProjection) {
  const CameraModel c = sim.sem->parallelCamera();
  EXPECT_EQ(c.kind, CameraModelKind::kParallel);
  EXPECT_EQ(c.px, scene.sem.pxPerMetre());
  EXPECT_EQ(c.py, scene.sem.pyPerMetre());
  EXPECT_EQ(c.u0, sim.sem->u0());
  EXPECT_EQ(c.v0, sim.sem->v0());
  EXPECT_EQ(c.width, sim.sem->width());
  EXPECT_EQ(c.height, sim.sem->height());
}

TEST_F(HybridServoCamera, APerspectiveCameraIsRefusedNamingTheParallelLaw) {
  CameraModel c = sim.sem->parallelCamera();
  c.kind = CameraModelKind::kPerspective;
  c.px = c.py = 4000;
  const std::string m =
      test::errorOf([&] { HybridServo(*sim.sem, *sim.stage, sim.cMf, c, beamModelFromSettings(scene.sem)); });
  EXPECT_NE(m.find("parallel"), std::string::npos) << m;
}

TEST_F(HybridServoCamera, AnInvalidCameraIsRefused) {
  CameraModel c = sim.sem->parallelCamera();
  c.px = 0;
  EXPECT_THROW(HybridServo(*sim.sem, *sim.stage, sim.cMf, c, beamModelFromSettings(scene.sem)), Error);
}

TEST_F(HybridServoCamera, ACameraForOtherFramesIsRefusedWhenTheDesiredViewIsSet) {
  HybridServoOptions o;
  DesiredView d;
  ASSERT_TRUE(acquireDesired(*sim.sem, o, 2, sim.sampleInSem(sim.clock->now()), &d).isOk());
  CameraModel c = sim.sem->parallelCamera();
  c.width *= 2, c.height *= 2;
  HybridServo servo(*sim.sem, *sim.stage, sim.cMf, c, beamModelFromSettings(scene.sem), o);
  const std::string m = test::errorOf([&] { servo.setDesired(d); });
  EXPECT_NE(
      m.find(std::to_string(c.width) + "x" + std::to_string(c.height) + " images, the desired frames are " +
             std::to_string(sim.sem->width()) + "x" + std::to_string(sim.sem->height())),
      std::string::npos)
      << m;
}

}  // namespace
}  // namespace semvs
