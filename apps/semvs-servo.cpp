// semvs-servo: hybrid 6-DoF visual servoing on the simulated SEM. Acquires the desired frames at the scene's
// stage.desired_pose (as a lab would: the stage is moved there and frames are scanned at the run's scan
// speed), moves the stage to stage.initial_pose, and servos back; reports the true final pose error.
// With --devices the stage and the SEM come from a device plugin; the scene then gives the servo's model
// (camera, cMf, beam) and the two poses, and the pose error is the stage's reported one. --camera FILE takes
// the servo's model of the SEM camera from a calibration file instead of the scene's pixel size;
// --stage-calibration FILE its cMf from semvs-calibrate-stage's stage.yaml, --beam FILE its beam from
// semvs-autofocus's beam.yaml, instead of the simulator's truth (docs/stage-calibration.md).
#include "cli.hpp"
#include "devices.hpp"
#include "interrupt.hpp"

#include "semvs/calibration/camera_file.hpp"
#include "semvs/calibration/stage_calibration_file.hpp"
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/output_set.hpp"
#include "semvs/io/plot.hpp"
#include "semvs/io/scene.hpp"
#include "semvs/io/usage_error.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <sstream>

namespace fs = std::filesystem;
using semvs::Error;

namespace {

const char* kProgram = "semvs-servo";
constexpr int kDesiredFrames = 8;  // per wobble side, averaged into the references

semvs::StagePose poseError(const semvs::StagePose& p, const semvs::StagePose& d) {
  return {p.x - d.x, p.y - d.y, p.z - d.z, p.rx_deg - d.rx_deg, p.ry_deg - d.ry_deg, p.rz_deg - d.rz_deg};
}

struct Row {
  semvs::ServoIteration it;
  semvs::StagePose error;  // true stage pose minus desired at the end of the iteration's frame
};

// I - I* as an 8-bit image: 128 + difference, clipped.
cv::Mat differenceImage(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat d = a - b, out;
  d.convertTo(out, CV_8U, 1.0, 128.0);
  return out;
}

// What --plots DIR holds: writePlots' five plots and the two I - I* images.
const char* const kPlotFiles[] = {"error_translation.png", "error_rotation.png",   "error_log.png",
                                  "velocity_linear.png",   "velocity_angular.png", "diff_start.png",
                                  "diff_end.png"};

void writePlots(semvs::OutputSet& outputs, const std::string& dir, const std::vector<Row>& rows) {
  std::vector<double> it;
  for (const Row& r : rows) it.push_back(r.it.iteration);
  auto series = [&](const std::string& label, const std::function<double(const Row&)>& f) {
    semvs::PlotSeries s;
    s.label = label;
    s.x = it;
    for (const Row& r : rows) s.y.push_back(f(r));
    return s;
  };
  semvs::PlotOptions o;
  o.x_label = "iteration";
  o.title = "translation error (true stage pose - desired)";
  o.y_label = "um";
  semvs::savePlot(outputs, dir + "/error_translation.png",
                  {series("x", [](const Row& r) { return r.error.x * 1e6; }),
                   series("y", [](const Row& r) { return r.error.y * 1e6; }),
                   series("z", [](const Row& r) { return r.error.z * 1e6; })},
                  o);
  o.title = "rotation error (true stage pose - desired)";
  o.y_label = "deg";
  semvs::savePlot(outputs, dir + "/error_rotation.png",
                  {series("rx", [](const Row& r) { return r.error.rx_deg; }),
                   series("ry", [](const Row& r) { return r.error.ry_deg; }),
                   series("rz", [](const Row& r) { return r.error.rz_deg; })},
                  o);
  o.title = "|error| per DoF (log)";
  o.y_label = "um, deg";
  o.log_y = true;
  semvs::savePlot(outputs, dir + "/error_log.png",
                  {series("|x| um", [](const Row& r) { return std::abs(r.error.x) * 1e6; }),
                   series("|y| um", [](const Row& r) { return std::abs(r.error.y) * 1e6; }),
                   series("|z| um", [](const Row& r) { return std::abs(r.error.z) * 1e6; }),
                   series("|rx| deg", [](const Row& r) { return std::abs(r.error.rx_deg); }),
                   series("|ry| deg", [](const Row& r) { return std::abs(r.error.ry_deg); }),
                   series("|rz| deg", [](const Row& r) { return std::abs(r.error.rz_deg); })},
                  o);
  o.log_y = false;
  o.title = "stage command: linear velocity of the pivot (F)";
  o.y_label = "um/s";
  semvs::savePlot(outputs, dir + "/velocity_linear.png",
                  {series("vx", [](const Row& r) { return r.it.command(0) * 1e6; }),
                   series("vy", [](const Row& r) { return r.it.command(1) * 1e6; }),
                   series("vz", [](const Row& r) { return r.it.command(2) * 1e6; })},
                  o);
  o.title = "stage command: angular velocity (F)";
  o.y_label = "deg/s";
  semvs::savePlot(outputs, dir + "/velocity_angular.png",
                  {series("wx", [](const Row& r) { return semvs::rad2deg(r.it.command(3)); }),
                   series("wy", [](const Row& r) { return semvs::rad2deg(r.it.command(4)); }),
                   series("wz", [](const Row& r) { return semvs::rad2deg(r.it.command(5)); })},
                  o);
}

// --camera FILE: the camera model in it, which must be the parallel one of the servo's photometric law.
std::optional<semvs::CameraModel> loadServoCamera(const std::string& camera_file) {
  if (camera_file.empty()) return std::nullopt;
  return semvs::loadParallelCamera(camera_file, "the servo's photometric law");
}

// The servo's model of the SEM camera: the file's, which must be for the microscope's frames (exit 2), or
// the scene's pixel size with the image centre as (u0, v0), as the simulated SEM's.
semvs::CameraModel servoCamera(const std::string& camera_file, const std::optional<semvs::CameraModel>& file,
                               const semvs::SemSettings& scene, const semvs::Microscope& sem) {
  const unsigned w = sem.width(), h = sem.height();
  if (!file) {
    semvs::CameraModel m;  // parallel, no distortion
    m.px = scene.pxPerMetre(), m.py = scene.pyPerMetre(), m.u0 = (w - 1) / 2.0, m.v0 = (h - 1) / 2.0;
    m.width = w, m.height = h;
    return m;
  }
  if (file->width != w || file->height != h)
    throw semvs::UsageError(camera_file + ": the camera is for " + std::to_string(file->width) + "x" +
                            std::to_string(file->height) + " images, the microscope's frames are " +
                            std::to_string(w) + "x" + std::to_string(h));
  return *file;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Hybrid 6-DoF visual servoing on the simulated SEM for a scene file.", kProgram};
  std::string scene_file, json_out, log_out, plots_dir, camera_file, stage_file, beam_file;
  int max_iterations = 300;
  int slowest_scan_speed = 8;
  bool keep_scan_speed = false;
  app.add_option("--scene", scene_file, "scene file (YAML, see docs/scene-file.md)")
      ->required()
      ->check(semvs::cli::inputFile("scene"));
  app.add_option("--json", json_out, "write the run's summary as JSON to this file")
      ->check(semvs::cli::nonEmptyPath());
  app.add_option("--log", log_out, "write a CSV log (one row per iteration) to this file")
      ->check(semvs::cli::nonEmptyPath());
  app.add_option("--plots", plots_dir, "write error and velocity plots and I - I* images to this directory")
      ->check(semvs::cli::nonEmptyPath());
  app.add_option("--camera", camera_file,
                 "the SEM camera model: a calib.yaml of semvs-calibrate (parallel) or a ViSP camera XML "
                 "(docs/camera.md); default: the scene's pixel size and image centre")
      ->check(semvs::cli::inputFile("camera"));
  app.add_option("--stage-calibration", stage_file,
                 "the stage base in the SEM frame (cMf): a stage.yaml of semvs-calibrate-stage; default: the "
                 "simulator's (with --devices the scene's)")
      ->check(semvs::cli::inputFile("stage calibration"));
  app.add_option("--beam", beam_file,
                 "the beam model: a beam.yaml of semvs-autofocus --beam-output; default: the scene's SEM "
                 "settings")
      ->check(semvs::cli::inputFile("beam"));
  app.add_option("--max-iterations", max_iterations, "iteration budget (frames)")
      ->check(CLI::Range(1, 100000));
  app.add_option("--slowest-scan-speed", slowest_scan_speed,
                 "a sample too faint for the depth at the scene's scan speed is scanned slower, down to this "
                 "speed (docs/servo.md, \"A faint sample: a slower scan\")")
      ->check(CLI::Range(1, 8));
  app.add_flag("--keep-scan-speed", keep_scan_speed, "scan at the scene's speed whatever the sample")
      ->excludes("--slowest-scan-speed");
  semvs::cli::DeviceOptions devices;
  semvs::cli::addDeviceOptions(app, &devices)->excludes("--plots");
  app.footer(
      "Outputs (docs/outputs.md): checked before the run (each a regular file or new, none an input, exit 2 "
      "otherwise) and written together at its end, all or none.\nWith --devices the --scene is still "
      "required: it gives the servo's model of the devices (SEM camera and beam, stage base cMf) and the "
      "initial and desired poses; the pose error is then the stage's reported one, and --plots (which "
      "renders the simulator's noise-free images) is not available.");
  const int parsed = semvs::cli::parse(app, argc, argv);
  if (parsed >= 0) return parsed;

  return semvs::cli::run(kProgram, [&]() -> int {
    const auto wall0 = std::chrono::steady_clock::now();
    semvs::Scene scene = semvs::loadScene(scene_file);
    // The desired pose is where the references are taken: a pose outside the travel is the scene's fault,
    // named by its key (the simulation below would start there and blame stage.initial_pose).
    const semvs::Status reachable = semvs::SimulatedStageOptions().limits.check(scene.stage.desired_pose);
    if (!reachable) throw Error(scene_file + ": key 'stage.desired_pose': " + reachable.toString());
    // Checked before the run, written together after it (docs/outputs.md).
    semvs::OutputSet outputs;
    semvs::cli::declareSceneInputs(outputs, scene_file, scene);
    if (!camera_file.empty()) outputs.addInput(camera_file, "--camera");
    if (!stage_file.empty()) outputs.addInput(stage_file, "--stage-calibration");
    if (!beam_file.empty()) outputs.addInput(beam_file, "--beam");
    semvs::cli::declareRunOutputs(outputs, {json_out, log_out, plots_dir},
                                  {std::begin(kPlotFiles), std::end(kPlotFiles)});
    semvs::cli::declareDeviceInputs(outputs, devices);
    outputs.check();
    const std::optional<semvs::CameraModel> file_camera = loadServoCamera(camera_file);
    std::optional<semvs::StageCalibrationFile> file_stage;
    if (!stage_file.empty()) file_stage = semvs::loadStageCalibration(stage_file);
    std::optional<semvs::BeamFile> file_beam;
    if (!beam_file.empty()) file_beam = semvs::loadBeamModel(beam_file);
    semvs::HybridServoOptions options;
    options.max_iterations = max_iterations;
    options.adapt_scan_speed = !keep_scan_speed;
    options.slowest_scan_speed = slowest_scan_speed;
    options.validate();

    // Start at the desired pose, acquire the references there, then go to the start pose.
    const semvs::StagePose start = scene.stage.initial_pose, desired_pose = scene.stage.desired_pose;
    semvs::Scene at_desired = scene;
    at_desired.stage.initial_pose = desired_pose;
    semvs::Simulation sim;
    semvs::LoadedDevices lab;
    semvs::Stage* stage = nullptr;
    semvs::Microscope* microscope = nullptr;
    vpHomogeneousMatrix cMs_desired;
    semvs::CameraModel camera_model;
    semvs::Status st;
    if (devices.fromPlugin()) {
      lab = semvs::cli::openDevices(devices);
      stage = lab.stage.get(), microscope = lab.microscope.get();
      camera_model = servoCamera(camera_file, file_camera, scene.sem, *microscope);
      sim.cMf = semvs::semFromStageBase(scene);
      st = stage->move(desired_pose);
      if (!st) throw Error("stage.desired_pose " + desired_pose.toString() + ": " + st.toString());
      cMs_desired =
          (file_stage ? file_stage->cMf() : sim.cMf) * semvs::platformFromPose(desired_pose, stage->pivot());
    } else {
      sim = semvs::makeSimulation(at_desired);
      stage = sim.stage.get(), microscope = sim.sem.get();
      camera_model = servoCamera(camera_file, file_camera, scene.sem, *microscope);
      cMs_desired = sim.sampleInSem(sim.clock->now());
      // The file replaces the simulator's cMf only: the platform pose stays the simulator's, as without it.
      if (file_stage) cMs_desired = file_stage->cMf() * sim.stage->platformPoseAt(sim.clock->now());
    }
    const vpHomogeneousMatrix model_cMf = file_stage ? file_stage->cMf() : sim.cMf;
    semvs::BeamModel beam = semvs::beamModelFromSettings(scene.sem);
    if (file_beam) {
      beam.alpha = file_beam->alpha_rad, beam.probe_size = file_beam->probe_diameter_m;
      beam.pixel_size = 1.0 / camera_model.px;
      beam.validate();
    }
    // The pose error's pose: the simulator's truth, or what the lab's stage reports (NaN if it cannot).
    auto stagePose = [&]() {
      semvs::StagePose p;
      if (sim.stage) return sim.stage->currentPose();
      if (!stage->getPose(&p)) p = {NAN, NAN, NAN, NAN, NAN, NAN};
      return p;
    };
    // Ctrl-C: the stage stops from the watcher thread, the servo ends "stopped by request" (interrupt.hpp).
    const semvs::cli::OnInterrupt stop_stage("before the servo started", [stage] { stage->stop(); });
    semvs::DesiredView desired;
    st = semvs::acquireDesired(*microscope, options, kDesiredFrames, cMs_desired, &desired);
    if (!st) throw Error("acquiring the desired frames: " + st.toString());
    semvs::cli::checkInterrupted("while acquiring the desired frames");
    // A faint sample is taken again at a slower scan (HybridServoOptions::adapt_scan_speed): say so, since
    // it sets the run's frame time.
    for (std::size_t i = 1; i < desired.scan_speed_trials.size(); ++i) {
      const auto &a = desired.scan_speed_trials[i - 1], &b = desired.scan_speed_trials[i];
      std::printf(
          "desired view: scan speed %d -> %d (depth pair std %.2f um%s at noise %.1f grey levels; "
          "%.2f um at %.1f)\n",
          a.scan_speed, b.scan_speed, a.pair_depth_std * 1e6, a.response_measured ? "" : ", rough",
          a.frame_noise_std, b.pair_depth_std * 1e6, b.frame_noise_std);
    }
    if (!desired.scan_speed_trials.empty()) {
      const auto& last = desired.scan_speed_trials.back();
      std::printf("desired view: %.0f s of microscope time, at scan speed %d\n", desired.acquisition_time,
                  desired.scan_speed);
      // Beyond what the scan speeds allowed here: the depth converges later, on a band its noise widens.
      const int slowest = std::min(slowest_scan_speed, microscope->limits().scan_speed_max);
      if (options.measure_depth_response && last.pair_depth_std > options.target_depth_pair_std)
        std::printf(
            "desired view: depth pair std %.2f um%s at scan speed %d is above the %.2f um target (%s): "
            "the depth converges on a band widened by its noise, if at all\n",
            last.pair_depth_std * 1e6, last.response_measured ? "" : " (rough)", desired.scan_speed,
            options.target_depth_pair_std * 1e6,
            keep_scan_speed                 ? "--keep-scan-speed"
            : desired.scan_speed >= slowest ? "the slowest speed allowed"
                                            : "no slower scan promised less noise");
    }
    cv::Mat desired_clean, start_clean, end_clean;
    if (sim.sem) sim.sem->renderNoiseFree(cMs_desired, &desired_clean);
    st = stage->move(start);
    if (!st) throw Error("stage.initial_pose " + start.toString() + ": " + st.toString());
    if (sim.sem) sim.sem->renderNoiseFree(sim.sampleInSem(sim.clock->now()), &start_clean);
    const double sim_t0 = sim.clock ? sim.clock->now() : 0.0;

    // A signal also ends the scans (interrupt.hpp): the servo stops at its next frame or stage command.
    semvs::cli::InterruptibleMicroscope sem(*microscope);
    semvs::HybridServo servo(sem, *stage, model_cMf, camera_model, beam, options);
    servo.setDesired(desired);
    std::vector<Row> rows;
    const semvs::ServoSummary summary = servo.run([&](const semvs::ServoIteration& it) {
      Row r{it, poseError(stagePose(), desired_pose)};
      rows.push_back(r);
      // The depth error the law acts on (hybrid), else the measured focus-error difference.
      const double depth_err = !std::isfinite(it.focus_error) ? NAN
                               : options.law == semvs::ServoLaw::kHybrid
                                   ? it.step(2) * 1e6
                                   : (it.focus_error - it.desired_focus_error) * 1e6;
      // No depth measurement yet (the first frames of a focus wobble): a blank, not "+nan".
      char depth_text[32] = "      -";
      if (std::isfinite(depth_err)) std::snprintf(depth_text, sizeof depth_text, "%+7.3f", depth_err);
      std::printf(
          "iter %3d %-8s photometric_rms %7.2f  sharpness_error_um %s  |v| %.3e m/s  |w| %.3e rad/s\n",
          it.iteration, it.phase.c_str(), it.photometric_rms, depth_text, it.command.head<3>().norm(),
          it.command.tail<3>().norm());
      std::fflush(stdout);
    });
    semvs::cli::checkInterrupted("servo: " + summary.toString() + "; stage stopped");
    const semvs::StagePose final_error = poseError(stagePose(), desired_pose);
    // On the simulator, the error as the beam sees it: the stage's, less the SEM's slow image drift since the
    // desired view's references (the servo follows the view; a stage translation e moves the sample by
    // cRf e in the SEM frame).
    semvs::StagePose view_error = final_error;
    vpColVector drift_F(3, 0.0);
    if (sim.sem) {
      drift_F = sim.cMf.getRotationMatrix().t() * vpColVector(sim.sem->imageDrift(sim.clock->now()) -
                                                              sim.sem->imageDrift(desired.reference_time));
      view_error.x += drift_F[0], view_error.y += drift_F[1], view_error.z += drift_F[2];
    }
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
    std::printf("%s\nfinal pose error: %s\n", summary.toString().c_str(), final_error.toString().c_str());
    if (sim.sem)
      std::printf("final view error (image drift since the desired view removed): %s\n",
                  view_error.toString().c_str());

    if (!log_out.empty()) {
      std::ostringstream csv;
      csv << "iteration,time_s,phase,parity,photometric_rms,focus_error_m,desired_focus_error_m,err_x_m,err_"
             "y_m,"
             "err_z_m,err_rx_deg,err_ry_deg,err_rz_deg,cmd_vx,cmd_vy,cmd_vz,cmd_wx,cmd_wy,cmd_wz,step_x_m,"
             "step_y_m,"
             "step_z_m,step_rx_rad,step_ry_rad,step_rz_rad,mu\n";
      for (const Row& r : rows) {
        char buf[1024];
        const semvs::ServoIteration& i = r.it;
        std::snprintf(
            buf, sizeof buf,
            "%d,%.6f,%s,%d,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,"
            "%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.3g\n",
            i.iteration, i.time, i.phase.c_str(), i.parity, i.photometric_rms, i.focus_error,
            i.desired_focus_error, r.error.x, r.error.y, r.error.z, r.error.rx_deg, r.error.ry_deg,
            r.error.rz_deg, i.command(0), i.command(1), i.command(2), i.command(3), i.command(4),
            i.command(5), i.step(0), i.step(1), i.step(2), i.step(3), i.step(4), i.step(5), i.mu);
        csv << buf;
      }
      outputs.stage(log_out, csv.str());
    }
    if (!plots_dir.empty()) {
      writePlots(outputs, plots_dir, rows);
      sim.sem->renderNoiseFree(sim.sampleInSem(sim.clock->now()), &end_clean);
      outputs.stageImage(plots_dir + "/diff_start.png", differenceImage(start_clean, desired_clean));
      outputs.stageImage(plots_dir + "/diff_end.png", differenceImage(end_clean, desired_clean));
    }
    if (!json_out.empty()) {
      nlohmann::json j;
      j["converged"] = summary.converged;
      j["iterations"] = summary.iterations;
      j["registration_moves"] = summary.registration_moves;
      j["camera_source"] = camera_file.empty() ? std::string("scene") : camera_file;
      j["camera"] = camera_model.toString();
      const std::string truth = devices.fromPlugin() ? "scene" : "simulator";
      j["stage_calibration_source"] = stage_file.empty() ? truth : stage_file;
      j["beam_source"] = beam_file.empty() ? truth : beam_file;
      if (sim.clock) j["sim_time_s"] = sim.clock->now() - sim_t0;
      j["wall_time_s"] = wall;
      j["final_pose_error"] = {{"x_m", final_error.x},         {"y_m", final_error.y},
                               {"z_m", final_error.z},         {"rx_deg", final_error.rx_deg},
                               {"ry_deg", final_error.ry_deg}, {"rz_deg", final_error.rz_deg}};
      const semvs::PoseStd& sd = summary.final_pose_std;  // the estimate's predicted std (docs/servo.md)
      j["final_pose_std"] = {{"x_m", sd.x_m},       {"y_m", sd.y_m},       {"z_m", sd.z_m},
                             {"rx_deg", sd.rx_deg}, {"ry_deg", sd.ry_deg}, {"rz_deg", sd.rz_deg}};
      if (sim.sem) {
        j["final_view_error"] = {{"x_m", view_error.x},         {"y_m", view_error.y},
                                 {"z_m", view_error.z},         {"rx_deg", view_error.rx_deg},
                                 {"ry_deg", view_error.ry_deg}, {"rz_deg", view_error.rz_deg}};
        j["image_drift_m"] = {drift_F[0], drift_F[1], drift_F[2]};
      }
      j["depth_level"] = summary.depth_level;
      j["scan_speed"] = desired.scan_speed;
      j["desired_view_time_s"] = desired.acquisition_time;
      nlohmann::json trials = nlohmann::json::array();
      for (const auto& t : desired.scan_speed_trials)
        trials.push_back(
            {{"scan_speed", t.scan_speed},
             {"frame_noise_std", t.frame_noise_std},
             {"pair_depth_std_m",
              std::isfinite(t.pair_depth_std) ? nlohmann::json(t.pair_depth_std) : nlohmann::json(nullptr)},
             {"response_measured", t.response_measured}});
      j["scan_speed_trials"] = trials;
      j["jacobian_singular_values"] = summary.jacobian_singular_values;
      j["jacobian_singular_values_units"] =
          "stage twist columns per um and per mrad; photometric rows RMS grey levels, depth row um of focus "
          "error";
      j["photometric_singular_values"] = summary.photometric_singular_values;
      j["stage_limit_violations"] =
          summary.stage_limit_violations + (sim.stage ? sim.stage->limitInterventions() : 0);
      j["limit_interventions"] = summary.limit_interventions;
      j["stop_reason"] = semvs::toString(summary.stop_reason);
      j["stop_message"] = summary.message;
      j["working_distance_restored"] = summary.working_distance_restored;
      if (sim.sem) j["final_true_focus_error_m"] = sim.sem->focusError(sim.clock->now());
      outputs.stage(json_out, j.dump(2) + "\n");
    }
    semvs::cli::checkInterrupted("while writing the outputs");
    outputs.commit();
    // A converged run that left the SEM at W +- wobble failed too (the message says so).
    return summary.ok() ? semvs::cli::kExitOk : semvs::cli::kExitFailure;
  });
}
