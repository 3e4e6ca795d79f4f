// semvs-simulate: renders frames of the simulated SEM for a scene: one frame, a focus sweep with its
// sharpness curve, or a calibration set with ground truth.
#include "cli.hpp"
#include "interrupt.hpp"

#include "semvs/camera/parallel_projection.hpp"
#include "semvs/camera/perspective_projection.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/features/sharpness.hpp"
#include "semvs/io/output_set.hpp"
#include "semvs/io/plot.hpp"
#include "semvs/io/scene.hpp"

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <sstream>

namespace fs = std::filesystem;
using semvs::Error;

namespace {

const char* kProgram = "semvs-simulate";

std::vector<double> parseNumbers(const std::string& text, char sep, size_t count, const std::string& arg,
                                 const std::string& expected) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, sep)) {
    try {
      size_t used = 0;
      out.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw CLI::ValidationError(arg, "expected " + expected + ", got '" + text + "'");
    }
    if (!std::isfinite(out.back()))
      throw CLI::ValidationError(arg, "expected " + expected + ", got '" + text + "'");
  }
  if (out.size() != count) throw CLI::ValidationError(arg, "expected " + expected + ", got '" + text + "'");
  return out;
}

void moveStage(semvs::Simulation& sim, const semvs::StagePose& pose) {
  const semvs::Status st = sim.stage->move(pose);
  if (!st) throw Error("stage pose " + pose.toString() + ": " + st.toString());
}

cv::Mat acquire(semvs::Simulation& sim, semvs::Frame* frame) {
  const semvs::Status st = sim.sem->acquire(frame);
  if (!st) throw Error("acquiring a frame: " + st.toString());
  return semvs::asMat(frame->image).clone();
}

int renderOneFrame(semvs::Simulation& sim, const std::string& out, const std::vector<double>& pose,
                   semvs::OutputSet& outputs) {
  outputs.addImageOutput(out, "--frame");
  outputs.check();
  if (!pose.empty())
    moveStage(sim, semvs::StagePose::fromArray({pose[0], pose[1], pose[2], pose[3], pose[4], pose[5]}));
  semvs::Frame frame;
  const cv::Mat img = acquire(sim, &frame);
  outputs.stageImage(out, img);
  semvs::cli::checkInterrupted("while writing the outputs");
  outputs.commit();
  std::cout << "wrote " << out << " (" << img.cols << "x" << img.rows << ", focus error "
            << (sim.sem->workingDistance() - sim.sem->sampleFocusDistance(frame.timestamp)) << " m, DOF "
            << sim.sem->depthOfField() << " m)\n";
  return semvs::cli::kExitOk;
}

int focusSweep(semvs::Simulation& sim, const std::vector<double>& range, const std::string& dir,
               semvs::OutputSet& outputs) {
  const double from = range[0], to = range[1], step = range[2];
  if (!(step > 0))
    throw CLI::ValidationError("--focus-sweep", "STEP must be positive, got " + std::to_string(step));
  const double dir_sign = to >= from ? 1.0 : -1.0;
  // Counted in double first: a tiny STEP must not overflow the int.
  const double frames = std::floor(std::abs(to - from) / step + 1e-9) + 1;
  if (!(frames <= 100000))
    throw CLI::ValidationError("--focus-sweep", "more than 100000 frames; use a larger STEP");
  const int n = static_cast<int>(frames);
  // The whole range, before the first frame is rendered or anything written.
  const semvs::MicroscopeLimits& limits = sim.sem->limits();
  for (int i = 0; i < n; ++i) {
    const double wd = from + dir_sign * step * i;
    if (wd >= limits.working_distance_min && wd <= limits.working_distance_max) continue;
    char text[200];
    std::snprintf(text, sizeof text,
                  "working distance %.6g m (frame %d of %d) is outside the microscope's range [%.6g, %.6g] m",
                  wd, i + 1, n, limits.working_distance_min, limits.working_distance_max);
    throw CLI::ValidationError("--focus-sweep", text);
  }
  auto frameFile = [&](int i) {
    char name[64];
    std::snprintf(name, sizeof name, "frame_%04d.png", i);
    return (fs::path(dir) / name).string();
  };
  const std::string csv_file = (fs::path(dir) / "sweep.csv").string(),
                    plot_file = (fs::path(dir) / "sweep.png").string();
  outputs.addOutputDirectory(dir, "--out");
  for (int i = 0; i < n; ++i) outputs.addOutput(frameFile(i), "--out");
  outputs.addOutput(csv_file, "--out");
  outputs.addOutput(plot_file, "--out");
  outputs.check();
  std::ostringstream csv;
  csv << "working_distance_m,focus_error_m,normalized_variance,gradient_energy\n";
  std::vector<double> err_um, nv, ge;
  const double dof = sim.sem->depthOfField();
  for (int i = 0; i < n; ++i) {
    semvs::cli::checkInterrupted("at frame " + std::to_string(i + 1) + " of " + std::to_string(n));
    const double wd = from + dir_sign * step * i;
    const semvs::Status st = sim.sem->setWorkingDistance(wd);
    if (!st) throw Error("--focus-sweep: working distance " + std::to_string(wd) + " m: " + st.toString());
    semvs::Frame frame;
    const cv::Mat img = acquire(sim, &frame);
    const double err = wd - sim.sem->sampleFocusDistance(frame.timestamp);
    const double s = semvs::normalizedVariance(img), g = semvs::gradientEnergy(img);
    outputs.stageImage(frameFile(i), img);
    char line[256];
    std::snprintf(line, sizeof line, "%.9e,%.9e,%.9g,%.9g\n", wd, err, s, g);
    csv << line;
    err_um.push_back(err * 1e6), nv.push_back(s), ge.push_back(g);
    semvs::cli::progress(kProgram, i + 1, n, "focus error " + std::to_string(err * 1e6) + " um");
  }
  outputs.stage(csv_file, csv.str());

  // One plot, each measure normalised to its maximum so both fit on one axis.
  auto normalised = [](std::vector<double> v) {
    double m = 0;
    for (double x : v) m = std::max(m, x);
    if (m > 0)
      for (double& x : v) x /= m;
    return v;
  };
  semvs::PlotOptions po;
  po.title = "Sharpness against focus error (DOF = " + std::to_string(dof * 1e6).substr(0, 5) + " um)";
  po.x_label = "focus error (um)";
  po.y_label = "sharpness / max";
  po.v_lines = {-dof * 0.5e6, dof * 0.5e6};
  semvs::savePlot(
      outputs, plot_file,
      {{"normalized variance", err_um, normalised(nv)}, {"gradient energy", err_um, normalised(ge)}}, po);
  semvs::cli::checkInterrupted("while writing the outputs");
  outputs.commit();
  std::cout << "wrote " << n << " frames, " << csv_file << " and " << plot_file << "\n";
  return semvs::cli::kExitOk;
}

nlohmann::json poseJson(const vpHomogeneousMatrix& M) {
  const semvs::StagePose p = semvs::toStagePose(M);
  nlohmann::json m = nlohmann::json::array();
  for (int i = 0; i < 4; ++i) m.push_back({M[i][0], M[i][1], M[i][2], M[i][3]});
  return {{"xyz_rxyz_deg", {p.x, p.y, p.z, p.rx_deg, p.ry_deg, p.rz_deg}}, {"matrix", m}};
}

int calibrationSet(const semvs::Scene& scene, int n, const std::string& pattern_file, const std::string& dir,
                   semvs::OutputSet& outputs) {
  if (n < 1 || n > 1000) throw CLI::ValidationError("--calibration-set", "expected N in [1, 1000]");
  const semvs::PatternSpec spec = semvs::loadPatternSpec(pattern_file);
  auto viewFile = [&](int i) {
    char name[64];
    std::snprintf(name, sizeof name, "view_%02d.png", i);
    return std::string(name);
  };
  const std::string truth_file = (fs::path(dir) / "ground_truth.json").string();
  outputs.addInput(pattern_file, "--pattern");
  outputs.addOutputDirectory(dir, "--out");
  for (int i = 0; i < n; ++i) outputs.addOutput((fs::path(dir) / viewFile(i)).string(), "--out");
  outputs.addOutput(truth_file, "--out");
  outputs.check();
  // Cui & Marchand's calibration turns the rig 0..40 deg about z, past the SmarPod's +-15 deg: as on a
  // rotation stage under the sample, widen the simulated stage's rz travel for these views.
  semvs::SimulatedStageOptions stage_options;
  stage_options.limits.min.rz_deg = -45;
  stage_options.limits.max.rz_deg = 45;
  semvs::Simulation sim = semvs::makeSimulation(scene, semvs::makePatternTexture(spec), stage_options);
  const semvs::SemSettings& s = scene.sem;
  const double u0 = sim.sem->u0(), v0 = sim.sem->v0();
  const auto points = semvs::patternPoints(spec);
  const bool parallel = s.projection == semvs::CameraModelKind::kParallel;

  nlohmann::json views = nlohmann::json::array();
  for (int i = 0; i < n; ++i) {
    semvs::cli::checkInterrupted("at frame " + std::to_string(i + 1) + " of " + std::to_string(n));
    // Rotations about z from 0 to 40 deg and tilts up to 8 deg, as in Cui & Marchand's calibration. The tilt
    // directions stay within +-50 deg of the y axis: a parallel projection cannot tell a tilt from its mirror
    // image, and a real tilt stage also tilts one way (docs/calibration.md).
    const double t = n > 1 ? static_cast<double>(i) / (n - 1) : 0.0;
    const double rz = 40.0 * t;
    const double tilt = 8.0 * ((i % 4) / 3.0);
    const double dir_angle = semvs::deg2rad(90.0 + 50.0 * std::sin(1.7 * i));
    const semvs::StagePose pose{0, 0, 0, tilt * std::cos(dir_angle), tilt * std::sin(dir_angle), rz};
    moveStage(sim, pose);
    semvs::Frame frame;
    const cv::Mat img = acquire(sim, &frame);
    const std::string name = viewFile(i);
    outputs.stageImage((fs::path(dir) / name).string(), img);

    // Ground truth is the pose the renderer imaged (slow drift included) at mid-scan; for the perspective
    // model, in the frame of its centre of projection (on the axis, projectionCentreZ() from the SEM frame).
    vpHomogeneousMatrix cMo = sim.sem->imagedSamplePose(0.5 * (frame.scan_start + frame.timestamp));
    if (!parallel) cMo = vpHomogeneousMatrix(0, 0, -sim.sem->projectionCentreZ(), 0, 0, 0) * cMo;
    nlohmann::json uv = nlohmann::json::array();
    const Eigen::Matrix4d E = semvs::toEigen(cMo);
    const semvs::ParallelProjection parallel_model(s.pxPerMetre(), s.pyPerMetre(), u0, v0);
    const semvs::PerspectiveProjection perspective_model(s.pxPerMetre() * s.perspective_distance,
                                                         s.pyPerMetre() * s.perspective_distance, u0, v0);
    for (const auto& p : points) {
      const Eigen::Vector3d cX =
          E.topLeftCorner<3, 3>() * Eigen::Vector3d(p.x, p.y, p.z) + E.topRightCorner<3, 1>();
      const Eigen::Vector2d q = parallel ? parallel_model.project(cX) : perspective_model.project(cX);
      uv.push_back({q.x(), q.y()});
    }
    views.push_back(
        {{"image", name}, {"stage_pose", pose.toArray()}, {"cMo", poseJson(cMo)}, {"points_px", uv}});
    semvs::cli::progress(kProgram, i + 1, n, "view");
  }

  nlohmann::json pts = nlohmann::json::array();
  for (const auto& p : points) pts.push_back({p.x, p.y, p.z});
  nlohmann::json gt = {
      {"projection", semvs::toString(s.projection)},
      {"px", parallel ? s.pxPerMetre() : s.pxPerMetre() * s.perspective_distance},
      {"py", parallel ? s.pyPerMetre() : s.pyPerMetre() * s.perspective_distance},
      {"px_unit", parallel ? "pixels per metre" : "pixels"},
      {"u0", u0},
      {"v0", v0},
      {"magnification", s.magnification},
      {"image_size", {s.width, s.height}},
      {"pattern",
       {{"type", spec.type == semvs::PatternSpec::Type::kChessboard ? "chessboard" : "circles"},
        {"cols", spec.cols},
        {"rows", spec.rows},
        {"spacing", spec.spacing}}},
      {"object_points", pts},
      {"views", views}};
  outputs.stage(truth_file, gt.dump(2) + "\n");
  semvs::cli::checkInterrupted("while writing the outputs");
  outputs.commit();
  std::cout << "wrote " << n << " views and " << truth_file << "\n";
  return semvs::cli::kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Renders frames of the simulated SEM for a scene file.", kProgram};
  std::string scene_file, frame_out, pose_text, sweep_text, out_dir, pattern_file;
  int calibration_n = 0;
  app.add_option("--scene", scene_file, "scene file (YAML, see docs/scene-file.md)")
      ->required()
      ->check(semvs::cli::inputFile("scene"));
  auto* frame_opt =
      app.add_option(
             "--frame", frame_out,
             "render one frame to this image file (.png, .pgm, .tif or another extension OpenCV writes)")
          ->check(semvs::cli::nonEmptyPath());
  app.add_option("--pose", pose_text, "stage pose x,y,z,rx,ry,rz (metres, degrees) for --frame")
      ->needs(frame_opt);
  auto* sweep_opt = app.add_option("--focus-sweep", sweep_text, "FROM:TO:STEP working distances in metres");
  auto* calib_opt = app.add_option("--calibration-set", calibration_n,
                                   "render N views of a calibration pattern (1 to 1000)")
                        ->check(CLI::Range(1, 1000));
  auto* pattern_opt = app.add_option("--pattern", pattern_file, "pattern file for --calibration-set")
                          ->check(semvs::cli::inputFile("pattern"));
  auto* out_opt = app.add_option("--out", out_dir, "output directory for --focus-sweep and --calibration-set")
                      ->check(semvs::cli::nonEmptyPath());
  calib_opt->needs(pattern_opt)->needs(out_opt);
  sweep_opt->needs(out_opt);
  frame_opt->excludes(sweep_opt)->excludes(calib_opt);
  sweep_opt->excludes(calib_opt);
  app.footer(
      "Outputs (docs/outputs.md): checked before rendering (each a regular file or new, none an input, exit "
      "2 "
      "otherwise) and written together at the end, all or none.");
  const int parsed = semvs::cli::parse(app, argc, argv);
  if (parsed >= 0) return parsed;
  if (!*frame_opt && !*sweep_opt && !*calib_opt) {
    semvs::cli::printError(kProgram, "one of --frame, --focus-sweep or --calibration-set is required");
    return semvs::cli::kExitUsage;
  }

  std::vector<double> pose, sweep;
  try {
    if (!pose_text.empty()) pose = parseNumbers(pose_text, ',', 6, "--pose", "6 numbers x,y,z,rx,ry,rz");
    if (*sweep_opt) sweep = parseNumbers(sweep_text, ':', 3, "--focus-sweep", "FROM:TO:STEP in metres");
    // Values the devices would refuse mid-run are refused here, as usage errors.
    if (!pose.empty()) {
      const semvs::StagePose p =
          semvs::StagePose::fromArray({pose[0], pose[1], pose[2], pose[3], pose[4], pose[5]});
      const semvs::Status st = semvs::SimulatedStageOptions().limits.check(p);
      if (!st) throw CLI::ValidationError("--pose", st.toString());
    }
    const semvs::MicroscopeLimits sem_limits;
    for (size_t i = 0; i + 1 < sweep.size(); ++i)
      if (!(sweep[i] >= sem_limits.working_distance_min && sweep[i] <= sem_limits.working_distance_max)) {
        std::ostringstream os;
        os << "FROM and TO must be working distances in [" << sem_limits.working_distance_min << ", "
           << sem_limits.working_distance_max << "] m, got '" << sweep_text << "'";
        throw CLI::ValidationError("--focus-sweep", os.str());
      }
  } catch (const CLI::ValidationError& e) {
    semvs::cli::printError(kProgram, e.what());
    return semvs::cli::kExitUsage;
  }

  return semvs::cli::run(kProgram, [&]() -> int {
    const semvs::Scene scene = semvs::loadScene(scene_file);
    // Each mode declares its outputs and checks them before it renders (docs/outputs.md).
    semvs::OutputSet outputs;
    semvs::cli::declareSceneInputs(outputs, scene_file, scene);
    try {
      if (*calib_opt) return calibrationSet(scene, calibration_n, pattern_file, out_dir, outputs);
      semvs::Simulation sim = semvs::makeSimulation(scene);
      if (*sweep_opt) return focusSweep(sim, sweep, out_dir, outputs);
      return renderOneFrame(sim, frame_out, pose, outputs);
    } catch (const CLI::ValidationError& e) {
      semvs::cli::printError(kProgram, e.what());
      return semvs::cli::kExitUsage;
    }
  });
}
