#pragma once
// The project's simulator (SimulatedSem + SimulatedStage) set up for the autofocus regression tests: the
// default scene's SEM (Table 1 noise, 1024x768, scan speed 2) at a chosen magnification with the scene's own
// gold texture (50 nm texture pixels: at 5000x and 10000x it is magnified, so the image holds less fine
// detail and the sharpness curve is flatter than at 1000x, a harder case than a scaled texture, which would
// make every magnification the same problem in DOF units), and the stage at the given pose (default: zero,
// the sample centre in the focus plane).

#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

namespace semvs::test {

inline Scene autofocusScene(double magnification = 1000, const StagePose& pose = {}, uint64_t seed = 1) {
  Scene scene = loadScene(dataPath("scenes/default.yaml"));
  scene.sem.magnification = magnification;
  scene.sem.seed = seed;
  scene.stage.initial_pose = pose;
  return scene;
}

}  // namespace semvs::test
