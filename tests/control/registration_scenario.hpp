#pragma once
// The coarse registration as the servo runs it, for the confidence tests: the first estimate of a run with
// the confidence gates off, whether the move it made brought the view home, and starts whose desired view is
// outside the 5000x field.
#include "semvs/core/pose.hpp"
#include "servo_scenario.hpp"
#include "test_support.hpp"

#include <cmath>
#include <random>
#include <vector>

namespace semvs::test {

struct Confidence {
  double psr = 0, second_peak = 0, response = 0;  // of the first estimate
  bool moved_home = false;  // after one registration move the next estimate was within 4 px and 0.3 deg
};

// The servo's options with the confidence gates off, for two registrations and no closed loop (the
// references are acquired as with the defaults).
inline HybridServoOptions registrationOptions() {
  HybridServoOptions o;
  o.min_registration_response = 0, o.min_registration_psr = 0, o.max_registration_second_peak = 1;
  o.registration_agreement = 1e9;
  o.max_registration_moves = 1;
  o.max_iterations = 4;  // two registrations, no closed loop
  // Nor a depth estimate: the desired view's depth response (120 frames on a faint texture) plays no part.
  o.measure_depth_response = false;
  return o;
}

// The first registration of a run from `start` to `desired` (acquireScenarioDesired of the scene with
// registrationOptions()) with the confidence gates off, and whether the move it made brought the view home
// (the second estimate small): a true match.
inline Confidence firstRegistration(Scene scene, const StagePose& start, const ScenarioDesiredView& desired) {
  scene.stage.initial_pose = start;
  const HybridServoOptions o = registrationOptions();
  std::vector<ServoIteration> reg;
  runScenario(scene, o, desired, [&](Simulation&, const ServoIteration& it) {
    if (it.phase == "register") reg.push_back(it);
  });
  Confidence c;
  if (reg.empty()) return c;
  c.response = reg[0].registration_response, c.psr = reg[0].registration_psr,
  c.second_peak = reg[0].registration_second_peak;
  if (reg.size() > 1) {
    const ServoIteration& r = reg[1];
    const double px = scene.sem.pxPerMetre();
    c.moved_home = std::hypot(r.step(0), r.step(1)) * px < 4 && std::abs(rad2deg(r.step(5))) < 0.3;
  }
  return c;
}

// 5000x, desired 5-deg tilted pose; the start's view 25 .. 40 um from the desired one (the field is 22.8 um
// wide): no part of the desired view is in the current frame along x, and none along y beyond 17.1 um.
inline Scene outOfFieldScene() {
  Scene s = loadScene(dataPath("scenes/gold_5000x.yaml"));
  s.stage.desired_pose = {0, 0, 0, 5.0, 0, 0};
  return s;
}
inline StagePose outOfFieldStart(const StagePose& d, std::mt19937& gen) {
  std::uniform_real_distribution<double> u(-1, 1), r(25e-6, 40e-6), a(0, 2 * M_PI);
  StagePose p = d;
  const double dist = r(gen), dir = a(gen);
  p.x += dist * std::cos(dir), p.y += dist * std::sin(dir);
  p.z += 12e-6 * u(gen), p.rx_deg += 3 * u(gen), p.ry_deg += 3 * u(gen), p.rz_deg += 10 * u(gen);
  return p;
}

}  // namespace semvs::test
