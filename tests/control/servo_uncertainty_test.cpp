// The servo's predicted uncertainty against the measured scatter on the simulated SEM (docs/servo.md, "Stop
// rules from the measured uncertainty"): at a fixed pose near the goal, repeated noisy frames give steps
// whose frame-to-frame scatter must be what the loop predicts from the residual noise and J^T J (the
// photometric DoFs; the drift of the simulated SEM removed), and depth errors whose scatter must be what the
// desired frames predicted (the depth).
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/features/sharpness.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>
#include <Eigen/QR>

#include <cmath>
#include <cstdio>
#include <memory>
#include <vector>

namespace semvs {
namespace {

// Std of the residual of the values about a + b parity + c t: the two desired images have their own fixed
// noise, so each parity's step has its own constant bias, and the simulated SEM drifts (0.2 nm/s, a ramp of
// the true pose): neither is scatter of the estimate.
double detrendedScatter(const std::vector<double>& v, const std::vector<int>& parity) {
  const int n = static_cast<int>(v.size());
  Eigen::MatrixXd A(n, 3);
  Eigen::VectorXd b(n);
  for (int i = 0; i < n; ++i) A(i, 0) = 1, A(i, 1) = parity[i], A(i, 2) = i, b(i) = v[i];
  const Eigen::VectorXd r = b - A * A.colPivHouseholderQr().solve(b);
  return std::sqrt(r.squaredNorm() / (n - 3));
}

double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

struct ServoUncertainty : ::testing::Test {
  Scene scene;
  Simulation sim;
  std::unique_ptr<HybridServo> servo;
  DesiredView desired;
  StagePose pose;
  int finest = 0;

  void SetUp() override {
    scene = loadScene(test::dataPath("scenes/default.yaml"));
    scene.stage.initial_pose = scene.stage.desired_pose;
    sim = makeSimulation(scene);
    HybridServoOptions o;
    ASSERT_TRUE(acquireDesired(*sim.sem, o, 8, sim.sampleInSem(sim.clock->now()), &desired).isOk());
    const CameraModel camera = sim.sem->parallelCamera();
    servo = std::make_unique<HybridServo>(*sim.sem, *sim.stage, sim.cMf, camera,
                                          beamModelFromSettings(scene.sem), o);
    servo->setDesired(desired);
    finest = static_cast<int>(o.pyramid.size()) - 1;
    // A fixed pose near the goal, as when the stop rule decides.
    StagePose p = scene.stage.desired_pose;
    p.x += 40e-9, p.y -= 30e-9, p.z += 0.5e-6, p.rz_deg += 0.002;
    ASSERT_TRUE(sim.stage->move(p).isOk());
    ASSERT_TRUE(sim.stage->getPose(&pose).isOk());
  }

  // fineStep on `frames` frames at alternating sides of the wobble, the stage standing still.
  std::vector<ServoIteration> iterate(int frames) {
    std::vector<ServoIteration> out;
    int parity = +1;
    for (int k = 0; k < frames; ++k) {
      EXPECT_TRUE(sim.sem->setWorkingDistance(desired.working_distance + parity * desired.wobble).isOk());
      Frame f;
      EXPECT_TRUE(sim.sem->acquire(&f).isOk());
      ServoIteration it;
      servo->fineStep(asMat(f.image), parity, finest, pose, &it);
      out.push_back(it);
      parity = -parity;
    }
    return out;
  }
};

TEST_F(ServoUncertainty, PredictedPhotometricStepStdIsWithin30PercentOfTheMeasuredScatter) {
  const std::vector<ServoIteration> its = iterate(90);
  const int skip = 10;  // the LM damping settles first
  const char* names[6] = {"x", "y", "z", "rx", "ry", "rz"};
  for (int dof : {0, 1, 3, 4, 5}) {
    std::vector<double> step, predicted;
    std::vector<int> parity;
    for (std::size_t i = skip; i < its.size(); ++i) {
      step.push_back(its[i].step(dof));
      predicted.push_back(its[i].step_std(dof));
      parity.push_back(its[i].parity);
    }
    const double measured = detrendedScatter(step, parity), pred = mean(predicted);
    std::printf("%s: predicted std %.4g, measured %.4g, ratio %.3f\n", names[dof], pred, measured,
                pred / measured);
    EXPECT_GT(pred, 0) << names[dof];
    EXPECT_NEAR(pred / measured, 1.0, 0.3)
        << names[dof] << ": predicted " << pred << ", measured " << measured;
  }
}

// The depth feature's predicted std of one pair's error (from the desired frames' scatter and the measured
// response) and of its running mean (from the mean's weights, neighbouring pairs sharing a frame).
TEST_F(ServoUncertainty, PredictedDepthErrorStdAndItsRunningMeanStdAreWithin30PercentOfTheMeasuredScatter) {
  const std::vector<ServoIteration> its = iterate(161);
  std::vector<double> e, filtered, predicted_filtered;
  const int skip = 11;  // the running mean forgets its start
  for (std::size_t i = skip; i < its.size(); ++i) {
    e.push_back(its[i].step(2));
    filtered.push_back(its[i].filtered_depth_error);
    predicted_filtered.push_back(its[i].step_std(2));
  }
  auto stddev = [](const std::vector<double>& v) {
    const double m = mean(v);
    double ss = 0;
    for (double x : v) ss += (x - m) * (x - m);
    return std::sqrt(ss / (static_cast<double>(v.size()) - 1));
  };
  const double predicted_pair = servo->depthErrorStd();
  std::printf("depth level %d: pair error std predicted %.4g m, measured %.4g m; running mean %.4g, %.4g\n",
              servo->depthLevel(), predicted_pair, stddev(e), mean(predicted_filtered), stddev(filtered));
  EXPECT_NEAR(predicted_pair / stddev(e), 1.0, 0.3)
      << "predicted " << predicted_pair << ", measured " << stddev(e);
  EXPECT_NEAR(mean(predicted_filtered) / stddev(filtered), 1.0, 0.3)
      << "predicted " << mean(predicted_filtered) << ", measured " << stddev(filtered);
}

}  // namespace
}  // namespace semvs
