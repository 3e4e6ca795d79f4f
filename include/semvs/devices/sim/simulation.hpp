#pragma once
// Wires a scene into a running simulation: one SimulatedClock shared by a SimulatedStage (the SmarPod
// holding the sample, starting at stage.initial_pose) and a SimulatedSem looking down at it
// (docs/frames.md: cMs(t) = cMf FMp(t)). The pieces are exposed through their interfaces and as the
// concrete simulated types, for ground truth and fault injection.

#include "semvs/devices/sim/simulated_sem.hpp"
#include "semvs/devices/sim/simulated_stage.hpp"
#include "semvs/io/scene.hpp"

#include <memory>

namespace semvs {

struct Simulation {
  Scene scene;
  std::shared_ptr<SimulatedClock> clock;
  std::shared_ptr<SimulatedStage> stage;
  std::shared_ptr<SimulatedSem> sem;
  vpHomogeneousMatrix cMf;  // stage base frame in the SEM frame

  // cMs at time t (advances the stage to t).
  vpHomogeneousMatrix sampleInSem(double t) const;
};

// cMf for a scene whose stage pose zero puts the sample centre on the axis at cZ = working_distance.
vpHomogeneousMatrix semFromStageBase(double working_distance);

// Loads the texture (or uses `texture` if given) and builds the simulation.
Simulation makeSimulation(const Scene& scene, std::shared_ptr<const SampleTexture> texture = nullptr);

}  // namespace semvs
