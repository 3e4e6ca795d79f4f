// semvs-calibrate-stage: calibrates the stage base against the SEM (cMf, docs/stage-calibration.md).
//   semvs-calibrate-stage (--scene S.yaml | --devices PLUGIN.so --device-config C.yaml) --camera calib.yaml
//                         --pattern P.yaml [--views N] [--seed S] [--rotation DEG] [--translation M]
//                         --output stage.yaml [--report report.json]
// Moves the stage through N poses around its current one (all checked against the stage's limits before
// any move), detects the pattern in a frame at each, and solves cMf by bundle adjustment of the eye-to-hand
// relation; cMf's depth comes from a sweep autofocus at the starting pose. The stage is stopped and put back
// where it was, and the working distance restored, at the end, also on failure. Progress on stderr.
#include "cli.hpp"
#include "devices.hpp"
#include "interrupt.hpp"

#include "semvs/autofocus/sweep_autofocus.hpp"
#include "semvs/calibration/camera_file.hpp"
#include "semvs/calibration/pattern_detection.hpp"
#include "semvs/calibration/stage_calibration.hpp"
#include "semvs/calibration/stage_calibration_file.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sim/sample_texture.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/features/sharpness.hpp"
#include "semvs/io/output_set.hpp"
#include "semvs/io/pattern_spec.hpp"
#include "semvs/io/scene.hpp"
#include "semvs/io/usage_error.hpp"
#include "semvs/tracking/focus_curve_fit.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <random>

using semvs::Error;

namespace {

const char* kProgram = "semvs-calibrate-stage";

// The poses, around the starting pose q0: q0 itself (the reference), three pure translations (x, y, z),
// a rotation about each axis, then seeded random combinations of both within the same amplitudes.
std::vector<semvs::StagePose> planPoses(const semvs::StagePose& q0, int n, uint64_t seed, double rot_deg,
                                        double trans) {
  std::vector<semvs::StagePose> out;
  auto add = [&](double dx, double dy, double dz, double drx, double dry, double drz) {
    out.push_back({q0.x + dx, q0.y + dy, q0.z + dz, q0.rx_deg + drx, q0.ry_deg + dry, q0.rz_deg + drz});
  };
  add(0, 0, 0, 0, 0, 0);
  add(trans, 0, 0, 0, 0, 0);
  add(0, trans, 0, 0, 0, 0);
  add(0, 0, trans, 0, 0, 0);
  add(0, 0, 0, rot_deg, 0, 0);
  add(0, 0, 0, 0, rot_deg, 0);
  add(0, 0, 0, 0, 0, rot_deg);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  while (static_cast<int>(out.size()) < n) {
    const double a = u(rng), b = u(rng), c = u(rng), d = u(rng), e = u(rng), f = u(rng);
    add(trans * a, trans * b, trans * c, rot_deg * d, rot_deg * e, rot_deg * f);
  }
  out.resize(n);
  return out;
}

// The largest translation amplitude that keeps the pattern in the field, from where it lies in the
// reference frame: the smallest free margin around the pattern (its outer squares or circles included: one
// spacing beyond the outermost points), less what a rotation of rot_deg about the image centre moves its
// farthest point by and a border of 8 pixels the detector needs. Metres; can be negative.
double translationThatFits(const semvs::PatternDetection& d, const semvs::CameraModel& camera,
                           const semvs::PatternSpec& spec, double rot_deg) {
  double u0 = camera.width, u1 = 0, v0 = camera.height, v1 = 0;
  for (const auto& p : d.points) {
    u0 = std::min(u0, p.x()), u1 = std::max(u1, p.x());
    v0 = std::min(v0, p.y()), v1 = std::max(v1, p.y());
  }
  const double ex = spec.spacing * camera.px, ey = spec.spacing * camera.py;  // one spacing, pixels
  u0 -= ex, u1 += ex, v0 -= ey, v1 += ey;
  const double margin = std::min({u0 / camera.px, (camera.width - 1 - u1) / camera.px, v0 / camera.py,
                                  (camera.height - 1 - v1) / camera.py});
  const double cu = 0.5 * (camera.width - 1), cv = 0.5 * (camera.height - 1);
  const double reach = std::hypot(std::max(std::abs(u0 - cu), std::abs(u1 - cu)) / camera.px,
                                  std::max(std::abs(v0 - cv), std::abs(v1 - cv)) / camera.py);
  const double border = 8 / std::min(camera.px, camera.py);
  return margin - reach * rot_deg * M_PI / 180 - border;
}

// Puts the stage back at q0 and the SEM at its working distance, whatever ended the run.
class RestoreDevices {
 public:
  RestoreDevices(semvs::Stage& stage, semvs::Microscope& sem, const semvs::StagePose& q0)
      : stage_(stage), sem_(sem), q0_(q0), wd_(sem.workingDistance()) {}
  ~RestoreDevices() {
    if (done_) return;
    // Unwinding: the error or the interrupt that ends the run is the one reported; a throw from here would
    // end the process (std::terminate) without it.
    try {
      restore();
    } catch (const Error&) {
    }
  }
  RestoreDevices(const RestoreDevices&) = delete;
  RestoreDevices& operator=(const RestoreDevices&) = delete;
  // Throws semvs::Error if the stage or the SEM refuse.
  void restore() {
    done_ = true;
    // After Ctrl-C the stop is the operator's: no motion command follows it (docs/stage.md, "Threads").
    const semvs::Status moved = semvs::cli::interrupted() ? semvs::Status() : stage_.move(q0_);
    const semvs::Status stopped = stage_.stop();
    const semvs::Status wd = sem_.setWorkingDistance(wd_);
    if (!moved) throw Error("restoring the stage to " + q0_.toString() + ": " + moved.toString());
    if (!stopped) throw Error("stopping the stage: " + stopped.toString());
    if (!wd) throw Error("restoring the working distance: " + wd.toString());
  }

 private:
  semvs::Stage& stage_;
  semvs::Microscope& sem_;
  semvs::StagePose q0_;
  double wd_;
  bool done_ = false;
};

nlohmann::json matrixJson(const vpHomogeneousMatrix& M) {
  nlohmann::json m = nlohmann::json::array();
  for (int i = 0; i < 4; ++i) m.push_back({M[i][0], M[i][1], M[i][2], M[i][3]});
  return m;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Calibrates the stage base against the SEM (docs/stage-calibration.md).", kProgram};
  std::string scene_file, camera_file, pattern_file, output, report;
  int views = 12;
  uint64_t seed = 1;
  double rotation_deg = 3, translation = 20e-6;
  auto* scene_opt =
      app.add_option("--scene", scene_file, "scene file: the simulated stage and SEM (docs/scene-file.md)")
          ->check(semvs::cli::inputFile("scene"));
  app.add_option("--camera", camera_file,
                 "the SEM camera: a parallel calib.yaml of semvs-calibrate or a ViSP XML")
      ->required()
      ->check(semvs::cli::inputFile("camera"));
  app.add_option("--pattern", pattern_file,
                 "the pattern on the stage (with --scene the simulator renders it as the sample)")
      ->required()
      ->check(semvs::cli::inputFile("pattern"));
  app.add_option("--views", views, "stage poses to view (7 to 200)")->check(CLI::Range(7, 200));
  app.add_option("--seed", seed, "seed of the random poses after the first seven");
  app.add_option("--rotation", rotation_deg, "rotation amplitude about each axis, degrees (0.1 to 10)")
      ->check(semvs::cli::finiteIn(0.1, 10));
  app.add_option(
         "--translation", translation,
         "translation amplitude along each axis, metres (1e-6 to 1e-3; default 20e-6, or less where the "
         "pattern would leave the field)")
      ->check(semvs::cli::finiteIn(1e-6, 1e-3));
  app.add_option("--output", output, "stage.yaml: sem_from_stage_base and its std")
      ->required()
      ->check(semvs::cli::nonEmptyPath());
  app.add_option("--report", report, "JSON report: the views, their points and residuals, the solution")
      ->check(semvs::cli::nonEmptyPath());
  semvs::cli::DeviceOptions devices;
  semvs::cli::addDeviceOptions(app, &devices)->excludes(scene_opt);
  app.footer(
      "One of --scene or --devices. Outputs (docs/outputs.md): checked before the run (each a regular file "
      "or "
      "new, none an input, exit 2 otherwise) and written together at its end, all or none.");
  const int parsed = semvs::cli::parse(app, argc, argv);
  if (parsed >= 0) return parsed;
  if (scene_file.empty() && !devices.fromPlugin()) {
    semvs::cli::printError(kProgram, "one of --scene or --devices (with --device-config) is required");
    return semvs::cli::kExitUsage;
  }

  return semvs::cli::run(kProgram, [&]() -> int {
    semvs::OutputSet outputs;
    outputs.addInput(camera_file, "--camera");
    outputs.addInput(pattern_file, "--pattern");
    if (!scene_file.empty()) outputs.addInput(scene_file, "--scene");
    semvs::cli::declareDeviceInputs(outputs, devices);
    outputs.addOutput(output, "--output");
    if (!report.empty()) outputs.addOutput(report, "--report");
    outputs.check();

    const semvs::PatternSpec spec = semvs::loadPatternSpec(pattern_file);
    const semvs::CameraModel camera = semvs::loadCameraModel(camera_file);
    if (camera.kind != semvs::CameraModelKind::kParallel)
      throw semvs::UsageError(camera_file +
                              ": a perspective camera; the stage calibration needs the parallel "
                              "model (an SEM at about 500x and above)");
    semvs::Simulation sim;
    semvs::LoadedDevices lab;
    semvs::Stage* stage = nullptr;
    semvs::Microscope* microscope = nullptr;
    if (devices.fromPlugin()) {
      lab = semvs::cli::openDevices(devices);
      stage = lab.stage.get(), microscope = lab.microscope.get();
    } else {
      sim = semvs::makeSimulation(semvs::loadScene(scene_file), semvs::makePatternTexture(spec));
      stage = sim.stage.get(), microscope = sim.sem.get();
    }
    if (camera.width != microscope->width() || camera.height != microscope->height())
      throw semvs::UsageError(camera_file + ": the camera is for " + std::to_string(camera.width) + "x" +
                              std::to_string(camera.height) + " images, the microscope's frames are " +
                              std::to_string(microscope->width()) + "x" +
                              std::to_string(microscope->height()));
    semvs::StagePose q0;
    semvs::Status st = stage->getPose(&q0);
    if (!st) throw Error("reading the stage pose: " + st.toString());
    // Every pose is checked before the first move, so that a refused one leaves the stage untouched.
    auto plan = [&] {
      std::vector<semvs::StagePose> poses = planPoses(q0, views, seed, rotation_deg, translation);
      for (size_t i = 0; i < poses.size(); ++i) {
        const semvs::Status inside = stage->limits().check(poses[i]);
        if (!inside || !stage->isPoseReachable(poses[i]))
          throw Error(
              "view " + std::to_string(i) + " at " + poses[i].toString() + " is outside the stage's travel" +
              (inside ? "" : " (" + inside.toString() + ")") +
              "; use a smaller --rotation or --translation, or start nearer the middle of the travel");
      }
      return poses;
    };
    std::vector<semvs::StagePose> poses = plan();
    const semvs::cli::OnInterrupt stop_stage("before the calibration started", [stage] { stage->stop(); });
    RestoreDevices restore(*stage, *microscope, q0);

    // The depth gauge: where the pattern is sharpest at the starting pose. The sweep's best frame is only
    // good to a fraction of the DOF (the curve is flat there): a second pass centred on it, and the focus
    // curve fitted to the frames of both, give the peak and its std.
    std::cerr << kProgram << ": autofocus (sweep) at the starting pose " << q0.toString() << "\n";
    const semvs::AutofocusResult focus = semvs::sweepAutofocus(*microscope, semvs::SweepOptions());
    if (!focus.status || !std::isfinite(focus.working_distance))
      throw Error("autofocus at the starting pose: " + focus.summary());
    semvs::SweepOptions centred;
    centred.passes = {semvs::SweepOptions().passes.front()};
    const semvs::AutofocusResult around = semvs::sweepAutofocus(*microscope, centred);
    if (!around.status)
      throw Error("focus sweep around " + std::to_string(focus.working_distance) + " m: " + around.summary());
    std::vector<double> wd, sharpness;
    for (const semvs::AutofocusResult* r : {&focus, &around})
      for (const semvs::FocusSample& f : r->trace)
        wd.push_back(f.working_distance), sharpness.push_back(f.sharpness);
    const semvs::FocusCurveFit curve = semvs::fitFocusCurve(wd, sharpness);
    st = microscope->setWorkingDistance(curve.peak);
    if (!st)
      throw Error("setting the working distance to the focus " + std::to_string(curve.peak) +
                  " m: " + st.toString());
    semvs::cli::checkInterrupted("after the autofocus");
    if (app.count("--translation") == 0) {
      // The default amplitude, 20 um, made smaller where the pattern leaves less of the field free (a
      // higher magnification, a pattern off centre): measured on the reference frame, before any move.
      semvs::Frame frame;
      st = microscope->acquire(&frame);
      if (!st) throw Error("the reference frame: " + st.toString());
      const semvs::PatternDetection d = semvs::detectPattern(semvs::asMat(frame.image), spec);
      if (!d.found) throw Error("the reference frame at " + q0.toString() + ": " + d.reason);
      const double fits = translationThatFits(d, camera, spec, rotation_deg);
      if (fits < 1e-6)
        throw Error(
            "the pattern leaves less than 1 um of the field free to move in: use a pattern of a smaller "
            "spacing, a lower magnification or a smaller --rotation, or centre the pattern");
      if (fits < translation) {
        translation = fits;
        std::cerr << kProgram << ": translation amplitude " << translation * 1e6
                  << " um, so that the pattern stays in the field (--translation to set it)\n";
        poses = plan();
      }
    }

    semvs::StageCalibrationProblem problem;
    problem.camera = camera;
    for (const auto& p : semvs::patternPoints(spec)) problem.object_points.emplace_back(p.x, p.y, p.z);
    problem.reference_view = 0;
    problem.reference_depth = curve.peak;
    problem.reference_depth_std = curve.peak_std;
    std::vector<semvs::StagePose> reported;
    for (size_t i = 0; i < poses.size(); ++i) {
      st = stage->move(poses[i]);
      if (!st)
        throw Error("view " + std::to_string(i) + ": moving to " + poses[i].toString() + ": " +
                    st.toString());
      semvs::StagePose at;
      st = stage->getPose(&at);
      if (!st) throw Error("view " + std::to_string(i) + ": reading the stage pose: " + st.toString());
      semvs::Frame frame;
      st = microscope->acquire(&frame);
      if (!st) throw Error("view " + std::to_string(i) + ": acquiring a frame: " + st.toString());
      const semvs::PatternDetection d = semvs::detectPattern(semvs::asMat(frame.image), spec);
      if (!d.found)
        throw Error("view " + std::to_string(i) + " at " + at.toString() + ": " + d.reason +
                    " (the pattern must stay in the field: use a smaller --translation or --rotation)");
      problem.views.push_back({semvs::platformFromPose(at, stage->pivot()), d.points});
      reported.push_back(at);
      semvs::cli::progress(kProgram, static_cast<int>(i + 1), static_cast<int>(poses.size()), "view");
      semvs::cli::checkInterrupted("at view " + std::to_string(i + 1));
    }
    restore.restore();
    const semvs::StageCalibrationResult r = semvs::calibrateStage(problem);
    std::cerr << kProgram << ": " << r.message << "\n";

    semvs::StageCalibrationFile file;
    file.sem_from_stage_base = semvs::toStagePose(r.cMf);
    file.sem_from_stage_base_std = r.cMf_std;
    file.views = r.views;
    file.rms_px = r.rms_px;
    file.depth_source = "autofocus: focus curve fitted to a sweep";
    outputs.stage(output, semvs::stageCalibrationYaml(file));
    if (!report.empty()) {
      nlohmann::json v = nlohmann::json::array();
      for (size_t i = 0; i < problem.views.size(); ++i) {
        nlohmann::json pts = nlohmann::json::array();
        for (const auto& p : problem.views[i].points) pts.push_back({p.x(), p.y()});
        v.push_back({{"stage_pose", reported[i].toArray()},
                     {"FMp", matrixJson(problem.views[i].FMp)},
                     {"rms_px", r.view_rms_px[i]},
                     {"points_px", pts}});
      }
      nlohmann::json obj = nlohmann::json::array();
      for (const auto& p : problem.object_points) obj.push_back({p.x(), p.y(), p.z()});
      const nlohmann::json j = {{"sem_from_stage_base", file.sem_from_stage_base.toArray()},
                                {"sem_from_stage_base_std", file.sem_from_stage_base_std},
                                {"cMf", matrixJson(r.cMf)},
                                {"pMo", matrixJson(r.pMo)},
                                {"rms_px", r.rms_px},
                                {"iterations", r.iterations},
                                {"message", r.message},
                                {"camera", camera.toString()},
                                {"depth_source", file.depth_source},
                                {"reference_view", problem.reference_view},
                                {"reference_depth_m", problem.reference_depth},
                                {"reference_depth_std_m", problem.reference_depth_std},
                                {"autofocus", focus.summary() + "; " + curve.summary()},
                                {"object_points", obj},
                                {"views", v}};
      outputs.stage(report, j.dump(2) + "\n");
    }
    semvs::cli::checkInterrupted("while writing the outputs");
    outputs.commit();
    const semvs::StagePose& p = file.sem_from_stage_base;
    const auto& s = file.sem_from_stage_base_std;
    std::printf(
        "sem_from_stage_base: x %.4g +- %.2g m, y %.4g +- %.2g m, z %.6g +- %.2g m, rx %.4f +- %.2g, "
        "ry %.4f +- %.2g, rz %.4f +- %.2g deg\nrms %.4f px over %d views; wrote %s%s\n",
        p.x, s[0], p.y, s[1], p.z, s[2], p.rx_deg, s[3], p.ry_deg, s[4], p.rz_deg, s[5], r.rms_px, r.views,
        output.c_str(), report.empty() ? "" : (", " + report).c_str());
    return semvs::cli::kExitOk;
  });
}
