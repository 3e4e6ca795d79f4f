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
// The scene's cMf: its stage.sem_from_stage_base if given, else semFromStageBase(sem.working_distance).
vpHomogeneousMatrix semFromStageBase(const Scene& scene);

// Loads the texture (or uses `texture` if given) and builds the simulation, with a SmarPod of the default
// limits (SimulatedStageOptions{}). Throws semvs::Error naming the scene file and key (initial pose outside
// the travel, unreadable texture).
Simulation makeSimulation(const Scene& scene, std::shared_ptr<const SampleTexture> texture = nullptr);
// The same with the stage's options (limits, pivot, referencing, timings); their initial_pose is replaced by
// the scene's stage.initial_pose. For set-ups the SmarPod cannot reach, e.g. the calibration views of
// Cui & Marchand that turn 0..40 deg about z (a rotation stage under the sample): widen limits.max.rz_deg.
Simulation makeSimulation(const Scene& scene, std::shared_ptr<const SampleTexture> texture,
                          SimulatedStageOptions stage_options);

}  // namespace semvs
