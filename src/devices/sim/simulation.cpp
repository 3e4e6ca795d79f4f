#include "semvs/devices/sim/simulation.hpp"

#include <utility>

namespace semvs {

vpHomogeneousMatrix semFromStageBase(double working_distance) {
  // docs/frames.md: x_F = x_c, y_F = -y_c, z_F = -z_c (a rotation of 180 deg about x), origin on the axis
  // at cZ = W0, so that stage pose zero puts the sample centre in the focus plane.
  vpHomogeneousMatrix cMf;
  cMf[0][0] = 1;
  cMf[1][1] = -1;
  cMf[2][2] = -1;
  cMf[2][3] = working_distance;
  return cMf;
}

vpHomogeneousMatrix semFromStageBase(const Scene& scene) {
  return scene.stage.sem_from_stage_base ? toHomogeneous(*scene.stage.sem_from_stage_base)
                                         : semFromStageBase(scene.sem.working_distance);
}

vpHomogeneousMatrix Simulation::sampleInSem(double t) const {
  return cMf * stage->platformPoseAt(t);
}

Simulation makeSimulation(const Scene& scene, std::shared_ptr<const SampleTexture> texture) {
  return makeSimulation(scene, std::move(texture), SimulatedStageOptions{});
}

Simulation makeSimulation(const Scene& scene, std::shared_ptr<const SampleTexture> texture,
                          SimulatedStageOptions stage_options) {
  Simulation sim;
  sim.scene = scene;
  sim.clock = std::make_shared<SimulatedClock>(0.0);
  stage_options.initial_pose = scene.stage.initial_pose;
  try {
    sim.stage = std::make_shared<SimulatedStage>(sim.clock, stage_options);
  } catch (const Error& e) {
    // Name the scene key: the stage's own message names its option.
    throw Error((scene.path.empty() ? std::string("scene") : scene.path) +
                ": stage.initial_pose: " + e.what());
  }
  sim.cMf = semFromStageBase(scene);
  if (!texture) texture = loadRasterTexture(scene.sample.texture, scene.sample.texture_pixel_size);
  // The sample frame is the platform frame (docs/frames.md: s = P), so cMs(t) = cMf FMp(t). The provider
  // holds the stage, not the Simulation, so it stays valid when the Simulation is copied or moved.
  const vpHomogeneousMatrix cMf = sim.cMf;
  std::shared_ptr<SimulatedStage> stage = sim.stage;
  sim.sem = std::make_shared<SimulatedSem>(scene.sem, std::move(texture), sim.clock,
                                           [cMf, stage](double t) { return cMf * stage->platformPoseAt(t); });
  return sim;
}

}  // namespace semvs
