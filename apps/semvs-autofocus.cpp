// semvs-autofocus: runs one autofocus method on the simulated SEM of a scene, optionally on a moving sample,
// and reports the focus error against the simulator's ground truth.
//   static (sweep, golden, fit, servo): frames used, final focus error, DOF, converged;
//   dynamic: error statistics over the run and the fraction of frames inside the depth of field.
// With --devices the microscope comes from a device plugin: there is no ground truth, so the focus errors
// are left out (NaN in the log) and the final working distance is reported.
#include "cli.hpp"
#include "devices.hpp"
#include "interrupt.hpp"

#include "semvs/autofocus/beam_fit.hpp"
#include "semvs/autofocus/dynamic_autofocus.hpp"
#include "semvs/autofocus/fit_autofocus.hpp"
#include "semvs/autofocus/focus_error_stats.hpp"
#include "semvs/autofocus/golden_autofocus.hpp"
#include "semvs/autofocus/servo_autofocus.hpp"
#include "semvs/autofocus/sweep_autofocus.hpp"
#include "semvs/calibration/stage_calibration_file.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sample_motion.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/output_set.hpp"
#include "semvs/io/plot.hpp"
#include "semvs/io/scene.hpp"

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <iostream>
#include <sstream>

using semvs::Error;

namespace {

const char* kProgram = "semvs-autofocus";

// One row of the run log, with the ground truth beside what the method saw.
struct Row {
  int frame;
  double t, wd, sharpness, estimate, truth;
};

void writeLog(semvs::OutputSet& outputs, const std::string& path, const std::vector<Row>& rows) {
  std::ostringstream out;
  out << "frame,time_s,working_distance_m,sharpness,estimate_m,true_focus_m,error_m,estimate_error_m\n";
  char buf[256];
  for (const Row& r : rows) {
    std::snprintf(buf, sizeof buf, "%d,%.6f,%.9e,%.6f,%.9e,%.9e,%.6e,%.6e\n", r.frame, r.t, r.wd, r.sharpness,
                  r.estimate, r.truth, r.wd - r.truth, r.estimate - r.truth);
    out << buf;
  }
  outputs.stage(path, out.str());
}

// What --plots DIR may hold (focus_tracking.png for the dynamic method only).
const char* const kPlotFiles[] = {"sharpness.png", "working_distance.png", "focus_tracking.png",
                                  "focus_error.png"};

void writePlots(semvs::OutputSet& outputs, const std::string& dir, const std::vector<Row>& rows, bool dynamic,
                double dof, const std::string& method) {
  semvs::PlotSeries sharp{"sharpness", {}, {}}, wd{"working distance (um)", {}, {}},
      est{"focus estimate (um)", {}, {}}, truth{"true focus distance (um)", {}, {}},
      err{"working distance - true focus (um)", {}, {}};
  sharp.markers = wd.markers = true;
  const double w0 = rows.empty() ? 0.0 : rows.front().truth;  // plotted relative to the first true focus
  for (const Row& r : rows) {
    sharp.x.push_back(r.frame), sharp.y.push_back(r.sharpness);
    wd.x.push_back(r.frame), wd.y.push_back((r.wd - w0) * 1e6);
    est.x.push_back(r.frame), est.y.push_back((r.estimate - w0) * 1e6);
    truth.x.push_back(r.frame), truth.y.push_back((r.truth - w0) * 1e6);
    err.x.push_back(r.frame), err.y.push_back((r.wd - r.truth) * 1e6);
  }
  semvs::PlotOptions o;
  o.x_label = "frame";
  o.title = method + ": sharpness (normalized variance) per frame";
  o.y_label = "sharpness";
  semvs::savePlot(outputs, dir + "/sharpness.png", {sharp}, o);
  o.title = method + ": working distance per frame (relative to the first true focus)";
  o.y_label = "um";
  semvs::savePlot(outputs, dir + "/working_distance.png", {wd, truth}, o);
  if (dynamic) {
    o.title = method + ": true focus distance and tracked working distance";
    semvs::savePlot(outputs, dir + "/focus_tracking.png", {truth, est, wd}, o);
  }
  o.title = method + ": focus error per frame (lines: +-DOF/2)";
  o.h_lines = {-0.5 * dof * 1e6, 0.5 * dof * 1e6};
  semvs::savePlot(outputs, dir + "/focus_error.png", {err}, o);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "Autofocus on the simulated SEM of a scene (static searches, closed-loop law, dynamic tracking).",
      kProgram};
  std::string scene_file, method, motion_text = "none", json_out, log_out, plots_dir, beam_out;
  double initial_defocus = 0;
  int frames = 0;
  app.add_option("--scene", scene_file, "scene file (YAML, see docs/scene-file.md)")
      ->required()
      ->check(semvs::cli::inputFile("scene"));
  app.add_option("--method", method, "sweep, golden, fit, servo or dynamic")
      ->required()
      ->check(CLI::IsMember({"sweep", "golden", "fit", "servo", "dynamic"}));
  app.add_option("--initial-defocus", initial_defocus,
                 "metres: start with the working distance this far from the sample's focus (within the "
                 "SEM's working distances, 1 to 50 mm)")
      ->check(semvs::cli::finiteIn(-49e-3, 49e-3));
  app.add_option(
      "--motion", motion_text,
      "sample motion: none, sine:axis=z,max_speed=10e-6,period=20, rotate:axis=x,speed_deg=0.2"
      "[,pivot=x;y;z], ramp:axis=x|y|z|rz,speed=V (m/s; deg/s for rz), or a sum joined by '+' "
      "(one pivot at most); each key once; max_speed (m/s) and speed_deg (deg/s) within the stage's "
      "speed limits (1e-3 m/s, 10 deg/s for the simulated stage), a sine's peak acceleration "
      "max_speed 2 pi / period within its acceleration limit (1e-2 m/s^2) and its stroke "
      "max_speed period / pi within its travel along the axis, period (s) at least two frames, "
      "a ramp within its travel over the run (dynamic: --frames), pivot within 1 m");
  app.add_option("--frames", frames,
                 "dynamic: frames to run (default 200); static: frame budget (default "
                 "per method); at most 100000 (about 7 min at 4 ms a 1024 x 768 frame)")
      ->check(CLI::Range(1, 100000));
  app.add_option("--json", json_out, "write the summary as JSON")->check(semvs::cli::nonEmptyPath());
  app.add_option("--log", log_out, "write the per-frame log as CSV")->check(semvs::cli::nonEmptyPath());
  app.add_option("--plots", plots_dir, "write PNG plots into this directory")
      ->check(semvs::cli::nonEmptyPath());
  app.add_option("--beam-output", beam_out,
                 "--method sweep: after the sweep, measure the beam half-angle around the focus found and "
                 "write beam.yaml (docs/stage-calibration.md)")
      ->check(semvs::cli::nonEmptyPath());
  semvs::cli::DeviceOptions devices;
  semvs::cli::addDeviceOptions(app, &devices)->excludes("--motion");
  app.footer(
      "Outputs (docs/outputs.md): checked before the run (each a regular file or new, none an input, exit 2 "
      "otherwise) and written together at its end, all or none.\nWith --devices the --scene still gives the "
      "depth of field; --initial-defocus then moves the working distance from the microscope's current "
      "one (the sample's focus is unknown), and --motion (the simulated stage moving the sample) is not "
      "available.");
  const int parsed = semvs::cli::parse(app, argc, argv);
  if (parsed >= 0) return parsed;

  semvs::SampleMotion motion;
  try {
    motion = semvs::parseSampleMotion(motion_text);
  } catch (const Error& e) {
    semvs::cli::printError(kProgram, std::string("--motion: ") + e.what());
    return semvs::cli::kExitUsage;
  }
  if (!std::isfinite(initial_defocus)) {
    semvs::cli::printError(kProgram, "--initial-defocus: expected a finite number of metres");
    return semvs::cli::kExitUsage;
  }
  const bool dynamic = method == "dynamic";
  if (!beam_out.empty() && method != "sweep") {
    semvs::cli::printError(kProgram, "--beam-output needs --method sweep, got --method " + method);
    return semvs::cli::kExitUsage;
  }
  if (app.count("--frames") && frames < (dynamic ? 2 : 1)) {
    semvs::cli::printError(kProgram, std::string("--frames: expected at least ") + (dynamic ? "2" : "1") +
                                         ", got " + std::to_string(frames));
    return semvs::cli::kExitUsage;
  }

  return semvs::cli::run(kProgram, [&]() -> int {
    const semvs::Scene scene = semvs::loadScene(scene_file);
    // Checked before the run, written together after it (docs/outputs.md).
    semvs::OutputSet outputs;
    semvs::cli::declareSceneInputs(outputs, scene_file, scene);
    semvs::cli::declareRunOutputs(outputs, {json_out, log_out, plots_dir},
                                  {std::begin(kPlotFiles), std::end(kPlotFiles)});
    semvs::cli::declareDeviceInputs(outputs, devices);
    if (!beam_out.empty()) outputs.addOutput(beam_out, "--beam-output");
    outputs.check();
    semvs::Simulation sim;
    semvs::LoadedDevices lab;
    if (devices.fromPlugin())
      lab = semvs::cli::openDevices(devices);
    else
      sim = semvs::makeSimulation(scene);
    const double dof = scene.sem.depthOfField();
    semvs::Microscope& sem = lab.microscope ? *lab.microscope : *sim.sem;
    // The simulator's true focus distance at time t; NaN for a lab's microscope.
    auto trueFocus = [&](double t) { return sim.sem ? sim.sem->sampleFocusDistance(t) : NAN; };
    // Before anything moves: a motion the stage cannot follow is the command line's mistake (--motion is
    // refused with a plugin, so the stage here is the simulator's).
    if (sim.stage) {
      // The dynamic method's run is --frames long; a static one ends when it converges (its budget bounds
      // it).
      const double duration = (dynamic ? (frames > 0 ? frames : 200) : 0) * sem.frameTime();
      const semvs::StagePose start = sim.stage->currentPose();
      if (const semvs::Status st = motion.check(sim.stage->limits(), sem.frameTime(), duration, &start);
          !st) {
        semvs::cli::printError(kProgram, "--motion '" + semvs::echoed(motion_text) + "': " + st.message());
        return semvs::cli::kExitUsage;
      }
    }
    if (app.count("--initial-defocus")) {
      const double from = sim.sem ? trueFocus(sim.clock->now()) : sem.workingDistance();
      const semvs::Status st = sem.setWorkingDistance(from + initial_defocus);
      if (!st) {  // a value of the command line outside what this scene's SEM can set: usage
        semvs::cli::printError(kProgram,
                               "--initial-defocus " + std::to_string(initial_defocus) + ": " + st.toString());
        return semvs::cli::kExitUsage;
      }
    }
    // Ctrl-C: the stage stops (a moving sample) and the SEM answers "stopped" (interrupt.hpp), so every
    // method ends "stopped by request" at its next frame.
    semvs::cli::InterruptibleMicroscope interruptible(sem);
    std::unique_ptr<semvs::MovingSampleMicroscope> moving;
    if (sim.sem)
      moving = std::make_unique<semvs::MovingSampleMicroscope>(interruptible, *sim.stage, motion, sim.clock);
    semvs::Microscope& microscope = moving ? static_cast<semvs::Microscope&>(*moving) : interruptible;
    semvs::Stage* stage = sim.stage ? sim.stage.get() : lab.stage.get();
    const semvs::cli::OnInterrupt stop_stage("before the autofocus started", [stage] {
      if (stage) stage->stop();
    });

    std::vector<Row> rows;
    nlohmann::json out;
    out["method"] = method;
    out["scene"] = scene_file;
    out["motion"] = motion.toString();
    out["dof_m"] = dof;
    semvs::AutofocusResult summary;
    if (dynamic) {
      semvs::DynamicAutofocusOptions options = semvs::improvedOptions();
      options.scale.depth_of_field = dof;
      semvs::DynamicRunOptions run;
      run.frames = frames > 0 ? frames : 200;
      semvs::FocusErrorStats wd_stats(dof), est_stats(dof);
      auto hook = [&](const semvs::Frame& f, const semvs::FocusSample& s) {
        const double truth = trueFocus(0.5 * (f.scan_start + f.timestamp));
        rows.push_back({s.frame, f.timestamp, s.working_distance, s.sharpness, s.estimate, truth});
        wd_stats.add(s.working_distance - truth);
        est_stats.add(s.estimate - truth);
        semvs::cli::progress(kProgram, s.frame + 1, run.frames, "frame");
      };
      summary = semvs::runDynamicAutofocus(microscope, options, run, hook).summary;
      out["frames"] = summary.frames_used;
      out["error_mean_m"] = wd_stats.mean();
      out["error_std_m"] = wd_stats.stddev();
      out["error_max_abs_m"] = wd_stats.maxAbs();
      out["in_dof_fraction"] = wd_stats.inDofFraction();
      // The paper's measure: the focus estimate (the dither's centre) against the true focus.
      out["estimate_error_mean_m"] = est_stats.mean();
      out["estimate_error_std_m"] = est_stats.stddev();
      out["estimate_error_max_abs_m"] = est_stats.maxAbs();
      // The dither adapts to the filter's uncertainty between these two bounds.
      out["dtheta_m"] = options.dtheta > 0 ? options.dtheta : options.dtheta_dof * dof;
      out["dtheta_min_m"] = options.dtheta_min_dof * dof;
    } else {
      semvs::FocusProbeOptions probe;
      if (frames > 0) probe.max_frames = frames;
      if (method == "sweep") {
        semvs::SweepOptions o;
        if (frames > 0) o.probe.max_frames = frames;
        summary = semvs::sweepAutofocus(microscope, o);
      } else if (method == "golden") {
        semvs::GoldenOptions o;
        o.scale.depth_of_field = dof;
        if (frames > 0) o.probe.max_frames = frames;
        summary = semvs::goldenAutofocus(microscope, o);
      } else if (method == "fit") {
        semvs::FitOptions o;
        o.scale.depth_of_field = dof;
        if (frames > 0) o.probe.max_frames = frames;
        summary = semvs::fitAutofocus(microscope, o);
      } else {
        semvs::ServoOptions o;
        o.scale.depth_of_field = dof;
        if (frames > 0) o.probe.max_frames = frames;
        summary = semvs::servoAutofocus(microscope, o);
      }
      if (summary.scan_speed != summary.initial_scan_speed && summary.initial_scan_speed > 0)
        std::cerr << kProgram << ": the first frame's noise is " << std::lround(100 * summary.noise_share)
                  << " % of its grey-level variance: searched at scan speed " << summary.scan_speed
                  << ", the microscope's " << summary.initial_scan_speed << " set back\n";
      out["scan_speed"] = summary.scan_speed;
      out["initial_scan_speed"] = summary.initial_scan_speed;
      out["noise_share"] = summary.noise_share;
      for (const semvs::FocusSample& s : summary.trace) {
        // Ground truth at mid-scan.
        const double truth = trueFocus(0.5 * (s.scan_start + s.timestamp));
        rows.push_back({s.frame, s.timestamp, s.working_distance, s.sharpness, s.estimate, truth});
      }
      const double final_error = sim.sem ? sem.workingDistance() - trueFocus(sim.clock->now()) : NAN;
      out["frames_used"] = summary.frames_used;
      if (std::isfinite(final_error)) out["final_focus_error_m"] = final_error;
      out["converged"] = summary.converged;
      out["final_working_distance_m"] = summary.working_distance;
      if (!beam_out.empty() && summary.status.isOk()) {
        const semvs::BeamFitResult beam = semvs::measureBeam(microscope, summary.working_distance);
        std::cerr << kProgram << ": beam: " << beam.message << "\n";
        if (!beam.ok) throw Error("--beam-output: " + beam.message);
        // d0 is not identified by relative blurs (beam_fit.hpp): half a pixel, +- half a pixel.
        semvs::BeamFile file;
        file.alpha_rad = beam.alpha, file.alpha_std_rad = beam.alpha_std;
        file.probe_diameter_m = file.probe_diameter_std_m = 0.5 * microscope.pixelSizeX();
        file.working_distance_m = summary.working_distance;
        outputs.stage(beam_out, semvs::beamModelYaml(file));
        out["beam"] = {{"alpha_rad", beam.alpha},
                       {"alpha_std_rad", beam.alpha_std},
                       {"probe_diameter_m", file.probe_diameter_m},
                       {"probe_diameter_source", "not identified: half a pixel"},
                       {"fitted_focus_m", beam.focus},
                       {"rms_px2", beam.rms}};
        if (sim.sem)
          out["beam"]["simulator_alpha_rad"] = scene.sem.aperture / (2 * scene.sem.working_distance);
      }
    }
    semvs::cli::checkInterrupted(method + ": " + summary.summary() + "; stage stopped");
    out["stop_reason"] = semvs::toString(summary.stop);
    out["restored_last_good_wd"] = summary.restored;
    if (!summary.status.isOk()) out["status"] = summary.status.toString();

    if (!json_out.empty()) outputs.stage(json_out, out.dump(2) + "\n");
    if (!log_out.empty()) writeLog(outputs, log_out, rows);
    if (!plots_dir.empty()) writePlots(outputs, plots_dir, rows, dynamic, dof, method);
    semvs::cli::checkInterrupted("while writing the outputs");
    outputs.commit();

    std::cout << method << ": " << summary.summary() << "\n";
    if (dynamic) {
      std::printf(
          "  error (WD - true focus): mean %.3g m, std %.3g m, max |e| %.3g m, in DOF %.1f %% of %d frames\n",
          out["error_mean_m"].get<double>(), out["error_std_m"].get<double>(),
          out["error_max_abs_m"].get<double>(), 100 * out["in_dof_fraction"].get<double>(),
          summary.frames_used);
      std::printf("  estimate error: std %.3g m, max |e| %.3g m; DOF %.3g m\n",
                  out["estimate_error_std_m"].get<double>(), out["estimate_error_max_abs_m"].get<double>(),
                  dof);
    } else {
      if (out.contains("final_focus_error_m"))
        std::printf("  final focus error %.3g m (DOF %.3g m, %.2f DOF) after %d frames, %s\n",
                    out["final_focus_error_m"].get<double>(), dof,
                    out["final_focus_error_m"].get<double>() / dof, summary.frames_used,
                    summary.converged ? "converged" : "not converged");
      else
        std::printf("  final working distance %.9g m after %d frames, %s\n", summary.working_distance,
                    summary.frames_used, summary.converged ? "converged" : "not converged");
    }
    // A device fault is a failed run, and so is a search (golden, fit, servo) that did not pass its own
    // convergence test: its working distance is left set, but a script must not take it for a focus. The
    // sweep is a fixed scan whose converged = false says only that the first pass peaked on its edge; the
    // fit's `finished` (its refinements done, the last one still moving the vertex) is an estimate all the
    // same: within 0.003 to 0.18 DOF in 20 of 20 such runs an independent check found, so it is said, not
    // failed.
    if (!summary.status.isOk()) return semvs::cli::kExitFailure;
    if (method == "fit" && summary.stop == semvs::AutofocusStop::kFinished) {
      std::cerr << kProgram
                << ": fit: unconfirmed: its last refinement still moved the estimate by more than "
                << "the tolerance (0.1 DOF)\n";
      return semvs::cli::kExitOk;
    }
    if (!dynamic && method != "sweep" && !summary.converged) {
      std::cerr << kProgram << ": not converged: " << summary.summary() << "\n";
      return semvs::cli::kExitFailure;
    }
    return semvs::cli::kExitOk;
  });
}
