#pragma once
// A positioning run on the simulated SEM as the tests use it: desired frames acquired at the desired pose
// (slow scan, as a lab would), the stage moved to the start, the hybrid servo run, the true error read from
// the simulator.

#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <memory>
#include <random>

namespace semvs::test {

struct ScenarioResult {
  ServoSummary summary;
  // The true error as the beam sees it (metres, degrees, stage coordinates): the final stage pose minus the
  // desired one, less the SEM's slow image drift between the desired view's references and the last frame
  // (the servo rightly follows the view, and on a slow scan the drift over a run is tens of nanometres and
  // more: 0.2 nm/s over the 2000 s of 300 frames at scan speed 7).
  StagePose error;
  StagePose stage_error;  // the final stage pose minus the desired one, drift not removed
  double initial_focus_error = 0, final_focus_error = 0;  // true, from the simulator (metres)
  int stage_interventions = 0;                            // SimulatedStage::limitInterventions()
  // After run() returned: the stage's own status, and how far the true platform pose moved while the clock
  // ran on for a second (a stopped stage: kStopped and zero).
  MoveStatus status_after_run = MoveStatus::kMoving;
  double drift_after_run = -1;      // metres, translation of FMp
  double drift_after_run_rad = -1;  // largest change of an entry of FMp's rotation
  double working_distance_after_run = 0;
  double desired_working_distance = 0;
};

// Wraps the simulated SEM for the servo (fault injection); empty: the servo talks to the SEM directly.
using MicroscopeWrapper = std::function<std::unique_ptr<Microscope>(SimulatedSem&)>;
// The same for the stage: empty, the servo drives the simulated stage directly.
using StageWrapper = std::function<std::unique_ptr<Stage>(SimulatedStage&)>;

// A desired view with the simulator's image drift at its reference time (the truth runFromStart needs).
struct ScenarioDesiredView : DesiredView {
  vpTranslationVector drift;  // SEM frame, metres
};

namespace detail {

// The run from where the stage is in `sim` to the desired view, and the true errors afterwards.
inline ScenarioResult runFromStart(Simulation& sim, const Scene& s, const ScenarioDesiredView& desired,
                                   const HybridServoOptions& options,
                                   const std::function<void(Simulation&, const ServoIteration&)>& hook,
                                   const MicroscopeWrapper& wrap, const StageWrapper& wrap_stage) {
  ScenarioResult r;
  r.initial_focus_error = sim.sem->focusError(sim.clock->now());
  const CameraModel cam = sim.sem->parallelCamera();
  std::unique_ptr<Microscope> wrapped = wrap ? wrap(*sim.sem) : nullptr;
  Microscope& sem = wrapped ? *wrapped : *sim.sem;
  std::unique_ptr<Stage> wrapped_stage = wrap_stage ? wrap_stage(*sim.stage) : nullptr;
  Stage& stage = wrapped_stage ? *wrapped_stage : *sim.stage;
  HybridServo servo(sem, stage, sim.cMf, cam, beamModelFromSettings(s.sem), options);
  servo.setDesired(desired);
  r.summary = servo.run([&](const ServoIteration& it) {
    if (hook) hook(sim, it);
  });
  const StagePose p = sim.stage->currentPose(), d = s.stage.desired_pose;
  r.stage_error = {p.x - d.x,           p.y - d.y,           p.z - d.z,
                   p.rx_deg - d.rx_deg, p.ry_deg - d.ry_deg, p.rz_deg - d.rz_deg};
  // Matching the images puts the sample where the desired view saw it plus the drift since then: a stage
  // translation e moves the sample by cRf e in the SEM frame.
  const vpColVector drift_F =
      sim.cMf.getRotationMatrix().t() * vpColVector(sim.sem->imageDrift(r.summary.end_time) - desired.drift);
  r.error = r.stage_error;
  r.error.x += drift_F[0], r.error.y += drift_F[1], r.error.z += drift_F[2];
  r.final_focus_error = sim.sem->focusError(sim.clock->now());
  r.stage_interventions = sim.stage->limitInterventions();
  r.working_distance_after_run = sim.sem->workingDistance();
  r.desired_working_distance = desired.working_distance;
  r.status_after_run = sim.stage->moveStatus();
  const vpHomogeneousMatrix before = sim.stage->platformPoseAt(sim.clock->now());
  sim.clock->advance(1.0);
  const vpHomogeneousMatrix later = sim.stage->platformPoseAt(sim.clock->now());
  r.drift_after_run = (later.getTranslationVector() - before.getTranslationVector()).frobeniusNorm();
  // The largest change of a rotation-matrix entry: about the angle turned, for small angles.
  r.drift_after_run_rad = 0;
  for (unsigned i = 0; i < 3; ++i)
    for (unsigned j = 0; j < 3; ++j)
      r.drift_after_run_rad = std::max(r.drift_after_run_rad, std::abs(later[i][j] - before[i][j]));
  return r;
}

}  // namespace detail

// Desired frames: 8 per side at the scene's scan speed, averaged (noise / sqrt(8)).
inline ScenarioResult runScenario(const Scene& scene, const HybridServoOptions& options,
                                  const std::function<void(Simulation&, const ServoIteration&)>& hook = {},
                                  std::shared_ptr<const SampleTexture> texture = nullptr,
                                  const MicroscopeWrapper& wrap = {},
                                  const SimulatedStageOptions& stage_options = {},
                                  const StageWrapper& wrap_stage = {}) {
  Scene s = scene;
  const StagePose start = s.stage.initial_pose;
  s.stage.initial_pose = s.stage.desired_pose;  // acquire the desired images first
  Simulation sim = makeSimulation(s, texture, stage_options);
  ScenarioDesiredView desired;
  const vpHomogeneousMatrix cMs = sim.sampleInSem(sim.clock->now());
  Status st = acquireDesired(*sim.sem, options, 8, cMs, &desired);
  if (!st) throw Error("acquireDesired: " + st.toString());
  desired.drift = sim.sem->imageDrift(desired.reference_time);
  MoveOptions mo;
  st = sim.stage->move(start, mo);
  if (!st) throw Error("move to the start: " + st.toString());
  return detail::runFromStart(sim, s, desired, options, hook, wrap, wrap_stage);
}

// The desired view of a scene as runScenario acquires it (8 frames per side at the desired pose, the
// response frames), once for the several starts a test runs to the same desired pose: a lab takes its
// desired images once. Its simulation has a seed of its own, so that no run's frames repeat its noise.
inline ScenarioDesiredView acquireScenarioDesired(const Scene& scene, const HybridServoOptions& options,
                                                  std::shared_ptr<const SampleTexture> texture = nullptr) {
  Scene s = scene;
  s.stage.initial_pose = s.stage.desired_pose;
  s.sem.seed = scene.sem.seed + 0x5eed0000u;
  Simulation sim = makeSimulation(s, texture);
  ScenarioDesiredView desired;
  const Status st = acquireDesired(*sim.sem, options, 8, sim.sampleInSem(sim.clock->now()), &desired);
  if (!st) throw Error("acquireDesired: " + st.toString());
  desired.drift = sim.sem->imageDrift(desired.reference_time);
  return desired;
}

// A run from the scene's initial pose to a desired view prepared by acquireScenarioDesired for the same
// scene's desired pose (and options' wobble and depth levels).
inline ScenarioResult runScenario(const Scene& scene, const HybridServoOptions& options,
                                  const ScenarioDesiredView& desired,
                                  const std::function<void(Simulation&, const ServoIteration&)>& hook = {},
                                  std::shared_ptr<const SampleTexture> texture = nullptr,
                                  const MicroscopeWrapper& wrap = {},
                                  const SimulatedStageOptions& stage_options = {},
                                  const StageWrapper& wrap_stage = {}) {
  Simulation sim = makeSimulation(scene, texture, stage_options);
  return detail::runFromStart(sim, scene, desired, options, hook, wrap, wrap_stage);
}

// The servo's test box of starts around the desired pose: +-30 um (x, y), +-60 um (z), +-10 deg (rz),
// +-3 deg (rx, ry).
inline StagePose randomStart(const StagePose& desired, std::mt19937& gen) {
  std::uniform_real_distribution<double> u(-1, 1);
  StagePose p = desired;
  p.x += 30e-6 * u(gen), p.y += 30e-6 * u(gen), p.z += 60e-6 * u(gen);
  p.rx_deg += 3 * u(gen), p.ry_deg += 3 * u(gen), p.rz_deg += 10 * u(gen);
  return p;
}

// The servo's tolerances: |x|, |y| <= 20 nm, |z| <= 1 um, |rz| <= 0.005 deg, |rx|, |ry| <= 0.1 deg.
inline bool withinIssueTolerances(const StagePose& e) {
  return std::abs(e.x) <= 20e-9 && std::abs(e.y) <= 20e-9 && std::abs(e.z) <= 1e-6 &&
         std::abs(e.rz_deg) <= 0.005 && std::abs(e.rx_deg) <= 0.1 && std::abs(e.ry_deg) <= 0.1;
}

}  // namespace semvs::test
