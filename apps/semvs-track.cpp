// semvs-track: the defocus-aware template tracker (tracking/template_tracker.hpp) as a lab tool. Frames come
// from the simulated SEM of a scene (optionally on a moving sample), from a device plugin, or from an image
// sequence; per frame it writes the warp, the relative blur, the partial pose (X, Y, theta_z) with its std,
// and with --depth the sample's depth from the particle filter (tracking/particle_filter_depth.hpp). A lost
// frame is re-acquired with the coarse registration of the whole frame against the first one. Under
// --scene the simulator's ground truth is written beside the estimate (docs/tracking.md, "semvs-track").
#include "cli.hpp"
#include "devices.hpp"
#include "interrupt.hpp"

#include "semvs/autofocus/autofocus_result.hpp"
#include "semvs/calibration/camera_file.hpp"
#include "semvs/control/coarse_registration.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sample_motion.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/features/frame_check.hpp"
#include "semvs/features/sharpness.hpp"
#include "semvs/io/input_file.hpp"
#include "semvs/io/output_set.hpp"
#include "semvs/io/plot.hpp"
#include "semvs/io/scene.hpp"
#include "semvs/io/usage_error.hpp"
#include "semvs/tracking/focus_curve_fit.hpp"
#include "semvs/tracking/partial_pose.hpp"
#include "semvs/tracking/particle_filter_depth.hpp"
#include "semvs/tracking/template_tracker.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <regex>
#include <sstream>

using semvs::Error;
using semvs::UsageError;

namespace {

const char* kProgram = "semvs-track";
constexpr double kDeg = M_PI / 180;

// --images 'DIR/frame_%04d.png': exactly one integer conversion (%d, %0Nd), no other '%' but "%%".
bool validSequencePattern(const std::string& pattern) {
  static const std::regex conversion("%(0?[0-9]{0,2})d");
  int conversions = 0;
  for (size_t i = 0; i < pattern.size(); ++i) {
    if (pattern[i] != '%') continue;
    if (i + 1 < pattern.size() && pattern[i + 1] == '%') {
      ++i;
      continue;
    }
    std::smatch m;
    const std::string rest = pattern.substr(i);
    if (!std::regex_search(rest, m, conversion, std::regex_constants::match_continuous)) return false;
    ++conversions;
    i += m.length(0) - 1;
  }
  return conversions == 1;
}

std::string sequencePath(const std::string& pattern, int index) {
  char buf[4096];
  std::snprintf(buf, sizeof buf, pattern.c_str(), index);
  return buf;
}

// --template x,y,w,h: four integers.
std::optional<cv::Rect> parseRect(const std::string& text) {
  int x = 0, y = 0, w = 0, h = 0;
  char tail = 0;
  if (std::sscanf(text.c_str(), "%d,%d,%d,%d%c", &x, &y, &w, &h, &tail) != 4) return std::nullopt;
  return cv::Rect(x, y, w, h);
}

// The tracker's own requirement (template_tracker.hpp): at least 8x8 px, 2 px inside the image.
void checkTemplateRect(const cv::Rect& r, int width, int height, const std::string& text) {
  if (r.width < 8 || r.height < 8 || r.x < 2 || r.y < 2 || r.x + r.width > width - 2 ||
      r.y + r.height > height - 2)
    throw UsageError("--template '" + semvs::echoed(text) + "': expected at least 8x8 px, 2 px inside the " +
                     std::to_string(width) + "x" + std::to_string(height) + " frame");
}

// A centred square of a quarter of the shorter side.
cv::Rect defaultTemplate(int width, int height) {
  const int side = std::max(8, std::min(width, height) / 4);
  return {(width - side) / 2, (height - side) / 2, side, side};
}

// ---------------------------------------------------------------------------------------------------------
// Ground truth on the simulated SEM (parallel projection only): what a rigid warp of the template can show
// of a frame scanned in bands while the sample moves. Each grid point of the template is put on the sample
// from the first frame (at the pose of the band that scanned it) and imaged in the current frame at the pose
// of the band that scans it there; the least-squares rigid fit of those points is the true warp. The scan
// turns a motion along x into a shear, which the rigid fit, like the tracker, reads partly as a rotation.

struct SimTruth {
  const semvs::SimulatedSem* sem = nullptr;
  semvs::ParallelProjection camera;
  Eigen::Vector2d c0;
  std::vector<Eigen::Vector2d> grid;    // relative to c0
  std::vector<Eigen::Vector3d> points;  // on the sample, frame s
  semvs::TemplateWarp last;             // the previous truth: where each point is looked for

  vpHomogeneousMatrix bandPose(const semvs::Frame& frame, double v) const {
    const int bands = sem->settings().scan_bands, H = static_cast<int>(sem->height());
    const int b = std::clamp(static_cast<int>(std::lround(v)), 0, H - 1) * bands / H;
    return sem->imagedSamplePose(frame.scan_start + (b + 0.5) * (frame.timestamp - frame.scan_start) / bands);
  }

  Eigen::Vector3d samplePoint(const vpHomogeneousMatrix& cMs, const Eigen::Vector2d& uv) const {
    const Eigen::Vector2d xy = camera.backProject(uv);
    const vpRotationMatrix R = cMs.getRotationMatrix();
    const vpTranslationVector t = cMs.getTranslationVector();
    const double z = t[2] - (R[0][2] * (xy.x() - t[0]) + R[1][2] * (xy.y() - t[1])) / R[2][2];
    const vpColVector s = cMs.inverse() * vpColVector({xy.x(), xy.y(), z, 1.0});
    return {s[0], s[1], s[2]};
  }

  Eigen::Vector2d imageOf(const vpHomogeneousMatrix& cMs, const Eigen::Vector3d& sP) const {
    const vpColVector c = cMs * vpColVector({sP.x(), sP.y(), sP.z(), 1.0});
    return camera.project(Eigen::Vector3d(c[0], c[1], c[2]));
  }

  void initialize(const semvs::Frame& first, const cv::Rect& rect) {
    c0 = Eigen::Vector2d(rect.x + 0.5 * (rect.width - 1), rect.y + 0.5 * (rect.height - 1));
    for (int i = 0; i < 11; ++i)
      for (int j = 0; j < 11; ++j) {
        grid.emplace_back((j - 5) * 0.1 * (rect.width - 1), (i - 5) * 0.1 * (rect.height - 1));
        const Eigen::Vector2d uv = c0 + grid.back();
        points.push_back(samplePoint(bandPose(first, uv.y()), uv));
      }
  }

  semvs::TemplateWarp warp(const semvs::Frame& frame) {
    const size_t n = grid.size();
    std::vector<Eigen::Vector2d> u(n);
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    for (size_t i = 0; i < n; ++i) {
      u[i] = imageOf(bandPose(frame, last.map(c0, grid[i]).y()), points[i]);
      u[i] = imageOf(bandPose(frame, u[i].y()), points[i]);  // the row it really lands on
      mean += u[i];
    }
    mean /= static_cast<double>(n);
    double dot = 0, cross = 0;
    for (size_t i = 0; i < n; ++i) {  // the grid is centred on c0: its mean is 0
      const Eigen::Vector2d d = u[i] - mean;
      dot += grid[i].dot(d);
      cross += grid[i].x() * d.y() - grid[i].y() * d.x();
    }
    last = {std::atan2(cross, dot), mean.x() - c0.x(), mean.y() - c0.y(), 1};
    return last;
  }
};

// ---------------------------------------------------------------------------------------------------------

struct Row {
  int frame = 0;
  double t = 0;
  semvs::TrackResult r;
  bool lost = false, reacquired = false;
  std::string blank;  // why the frame holds no texture (blank, saturated); "" when it was tracked
  semvs::PartialPose pose;
  double wd = NAN, z = NAN, z_std = NAN;
  semvs::TemplateWarp truth;
  semvs::PartialPose truth_pose;
  double truth_z = NAN;
};

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

void writeCsv(semvs::OutputSet& outputs, const std::string& path, const std::vector<Row>& rows, bool depth,
              bool truth) {
  std::ostringstream out;
  out << "frame,time_s,status,lost,reacquired,theta_deg,tx_px,ty_px,sigma_px,theta_std_deg,tx_std_px,"
         "ty_std_px,sigma_std_px,confidence,X_m,X_std_m,Y_m,Y_std_m,theta_z_deg,theta_z_std_deg";
  if (depth) out << ",working_distance_m,Z_m,Z_std_m";
  if (truth) out << ",true_theta_deg,true_tx_px,true_ty_px,true_X_m,true_Y_m,true_theta_z_deg";
  if (truth && depth) out << ",true_Z_m";
  out << "\n";
  using semvs::TrackResult;
  for (const Row& w : rows) {
    const auto& C = w.r.covariance;
    const auto& P = w.pose.covariance;
    out << w.frame << "," << fmt("%.6f", w.t) << ","
        << (w.frame == 0       ? "template"
            : !w.blank.empty() ? "no texture"
                               : toString(w.r.status))
        << "," << w.lost << "," << w.reacquired << "," << fmt("%.6f", w.r.warp.theta / kDeg) << ","
        << fmt("%.5f", w.r.warp.tx) << "," << fmt("%.5f", w.r.warp.ty) << "," << fmt("%.4f", w.r.sigma_px)
        << "," << fmt("%.3e", std::sqrt(C(TrackResult::kTheta, TrackResult::kTheta)) / kDeg) << ","
        << fmt("%.3e", std::sqrt(C(TrackResult::kTx, TrackResult::kTx))) << ","
        << fmt("%.3e", std::sqrt(C(TrackResult::kTy, TrackResult::kTy))) << ","
        << fmt("%.3e", w.r.sigma_std_px) << "," << fmt("%.4f", w.r.confidence) << "," << fmt("%.6e", w.pose.X)
        << "," << fmt("%.3e", std::sqrt(P(0, 0))) << "," << fmt("%.6e", w.pose.Y) << ","
        << fmt("%.3e", std::sqrt(P(1, 1))) << "," << fmt("%.6f", w.pose.theta_z_deg) << ","
        << fmt("%.3e", std::sqrt(P(2, 2)));
    if (depth) out << "," << fmt("%.9e", w.wd) << "," << fmt("%.9e", w.z) << "," << fmt("%.3e", w.z_std);
    if (truth)
      out << "," << fmt("%.6f", w.truth.theta / kDeg) << "," << fmt("%.5f", w.truth.tx) << ","
          << fmt("%.5f", w.truth.ty) << "," << fmt("%.6e", w.truth_pose.X) << ","
          << fmt("%.6e", w.truth_pose.Y) << "," << fmt("%.6f", w.truth_pose.theta_z_deg);
    if (truth && depth) out << "," << fmt("%.9e", w.truth_z);
    out << "\n";
  }
  outputs.stage(path, out.str());
}

// X, Y (um), theta_z (deg) and Z (um, from its first value) against time, one panel each, stacked.
void writePlot(semvs::OutputSet& outputs, const std::string& path, const std::vector<Row>& rows, bool depth,
               bool truth) {
  struct Panel {
    const char* name;
    const char* unit;
    std::function<double(const Row&)> value, true_value;
  };
  const double z0 = rows.empty() ? 0.0 : rows.front().z;
  const double tz0 = rows.empty() ? 0.0 : rows.front().truth_z;
  std::vector<Panel> panels = {{"X", "um", [](const Row& w) { return w.pose.X * 1e6; },
                                [](const Row& w) { return w.truth_pose.X * 1e6; }},
                               {"Y", "um", [](const Row& w) { return w.pose.Y * 1e6; },
                                [](const Row& w) { return w.truth_pose.Y * 1e6; }},
                               {"theta_z", "deg", [](const Row& w) { return w.pose.theta_z_deg; },
                                [](const Row& w) { return w.truth_pose.theta_z_deg; }}};
  if (depth)
    panels.push_back({"Z - Z(0)", "um", [z0](const Row& w) { return (w.z - z0) * 1e6; },
                      [z0, tz0](const Row& w) { return (w.truth_z - tz0) * 1e6; }});
  std::vector<cv::Mat> images;
  for (const Panel& p : panels) {
    semvs::PlotSeries est{std::string(p.name) + " tracked", {}, {}},
        gt{std::string(p.name) + " true", {}, {}};
    semvs::PlotSeries lost{"lost frames", {}, {}};
    lost.markers = true;
    lost.line = false;
    for (const Row& w : rows) {
      if (w.lost) {
        lost.x.push_back(w.t), lost.y.push_back(p.value(w));
        continue;
      }
      est.x.push_back(w.t), est.y.push_back(p.value(w));
      if (truth) gt.x.push_back(w.t), gt.y.push_back(p.true_value(w));
    }
    std::vector<semvs::PlotSeries> series{est};
    if (truth) series.push_back(gt);
    if (!lost.x.empty()) series.push_back(lost);
    semvs::PlotOptions o;
    o.title = std::string(p.name) + " against time" + (truth ? " (simulator's ground truth)" : "");
    o.x_label = "time (s)";
    o.y_label = p.unit;
    o.height = 360;
    images.push_back(semvs::renderPlot(series, o));
  }
  cv::Mat stacked;
  cv::vconcat(images, stacked);
  outputs.stageImage(path, stacked);
}

// The warp that puts the template where the coarse registration of the whole frame against the first says:
// a point at p in the frame is at c + R(a) (p - c) + d in the first frame, so the template point x (at
// c0 + x in the first frame) is at c + R(-a) (c0 + x - d - c) in this frame.
semvs::TemplateWarp warpFromCoarse(const semvs::CoarseRegistration& reg, const Eigen::Vector2d& c,
                                   const Eigen::Vector2d& c0) {
  const double a = -reg.angle_rad;
  const Eigen::Matrix2d R =
      (Eigen::Matrix2d() << std::cos(a), -std::sin(a), std::sin(a), std::cos(a)).finished();
  const Eigen::Vector2d t = c + R * (c0 - Eigen::Vector2d(reg.du, reg.dv) - c) - c0;
  return {a, t.x(), t.y(), 1};
}

// The sharpness the depth filter observes: the template's rectangle where the warp has taken it, clipped.
double templateSharpness(const cv::Mat& image, const cv::Rect& rect, const semvs::TemplateWarp& warp) {
  cv::Rect moved(rect.x + static_cast<int>(std::lround(warp.tx)),
                 rect.y + static_cast<int>(std::lround(warp.ty)), rect.width, rect.height);
  moved &= cv::Rect(0, 0, image.cols, image.rows);
  return semvs::gradientEnergy(image, moved.area() >= 64 ? moved : rect);
}

// --focus-curve FILE: a sweep as CSV, "working_distance_m,sharpness" per line (a header line allowed).
semvs::FocusCurveFit loadFocusCurve(const std::string& path) {
  std::istringstream in(semvs::readInputFile(path, semvs::kMaxTextFileBytes, "focus curve"));
  std::vector<double> w, g;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.empty() || (n == 1 && line.find_first_of("0123456789") != 0 && line[0] != '-' && line[0] != '.'))
      continue;
    double a = 0, b = 0;
    char tail = 0;
    if (std::sscanf(line.c_str(), "%lf,%lf %c", &a, &b, &tail) != 2 || !std::isfinite(a) || !std::isfinite(b))
      throw Error(path + ":" + std::to_string(n) + ": expected 'working_distance_m,sharpness', got '" +
                  semvs::echoed(line) + "'");
    w.push_back(a), g.push_back(b);
  }
  try {
    return semvs::fitFocusCurve(w, g);
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "Tracks a template of the sample frame after frame: warp, relative blur, partial pose "
      "(X, Y, theta_z) and, with --depth, the depth from the particle filter.",
      kProgram};
  std::string scene_file, motion_text = "none", images, camera_file, template_text, focus_curve_file;
  std::string csv_out, json_out, plot_out;
  int frames = 0;
  bool depth = false, no_blur = false;
  double dof_option = 0, frame_period = 1;
  CLI::Option* scene_opt = app.add_option("--scene", scene_file,
                                          "scene file: the simulated SEM and stage "
                                          "(YAML, docs/scene-file.md)")
                               ->check(semvs::cli::inputFile("scene"));
  CLI::Option* motion_opt =
      app.add_option("--motion", motion_text,
                     "with --scene, the sample's motion during the run, as semvs-autofocus's: none, "
                     "sine:axis=x,max_speed=10e-6,period=20 or rotate:axis=z,speed_deg=2[,pivot=x;y;z]");
  CLI::Option* images_opt =
      app.add_option("--images", images,
                     "an image sequence, a printf pattern with one integer conversion "
                     "('DIR/frame_%04d.png'), read from index 0 (or 1 if there is no 0) to the first missing "
                     "index")
          ->check(semvs::cli::nonEmptyPath());
  app.add_option("--camera", camera_file,
                 "the SEM camera model (a calib.yaml of semvs-calibrate or a ViSP camera XML, parallel; "
                 "docs/camera.md); default: the scene's, or the microscope's pixel size and image centre; "
                 "with --images and no --camera X and Y are not given (nan)")
      ->check(semvs::cli::inputFile("camera"));
  app.add_option("--template", template_text,
                 "x,y,w,h: the template's rectangle in the first frame, pixels (default: a centred square of "
                 "a quarter of the shorter side)");
  app.add_option("--frames", frames,
                 "frames to track after the first (default 100; images: all), at most "
                 "100000")
      ->check(CLI::Range(1, 100000));
  app.add_flag("--depth", depth,
               "estimate the depth Z by the particle filter: the focus curve from a sweep on the template at "
               "start (with a microscope) or from --focus-curve; the frames are then scanned with a focus "
               "wobble of DOF/4");
  app.add_flag(
      "--no-blur", no_blur,
      "register the warp alone (no relative blur parameter): for a focus that does not change, where "
      "the blur estimate only absorbs noise and what a rigid warp cannot model");
  app.add_option("--focus-curve", focus_curve_file,
                 "with --depth: a sweep as CSV 'working_distance_m,sharpness' per line, instead of sweeping "
                 "(required with --images)")
      ->check(semvs::cli::inputFile("focus curve"));
  app.add_option("--dof", dof_option,
                 "with --depth and --devices: the depth of field, metres (sets the sweep, +-4 DOF in DOF/4 "
                 "steps, the wobble and the prior); default with --scene: the scene's")
      ->check(semvs::cli::finiteIn(1e-9, 1e-2));
  app.add_option("--frame-period", frame_period, "with --images: seconds between frames (default 1)")
      ->check(semvs::cli::finiteIn(1e-6, 1e6));
  app.add_option("--output", csv_out, "the per-frame track as CSV (docs/tracking.md gives the columns)")
      ->required()
      ->check(semvs::cli::nonEmptyPath());
  app.add_option("--json", json_out, "the summary as JSON")->check(semvs::cli::nonEmptyPath());
  app.add_option("--plot", plot_out, "X, Y, theta_z (and Z) against time, PNG")
      ->check(semvs::cli::nonEmptyPath());
  semvs::cli::DeviceOptions devices;
  CLI::Option* devices_opt = semvs::cli::addDeviceOptions(app, &devices);
  scene_opt->excludes(devices_opt)->excludes(images_opt);
  images_opt->excludes(devices_opt)->excludes(motion_opt);
  devices_opt->excludes(motion_opt);
  app.footer(
      "One frame source: --scene, --devices with --device-config, or --images. Outputs (docs/outputs.md): "
      "checked before the run and written together at its end, all or none.");
  const int parsed = semvs::cli::parse(app, argc, argv);
  if (parsed >= 0) return parsed;

  auto usage = [](const std::string& message) {
    semvs::cli::printError(kProgram, message);
    return semvs::cli::kExitUsage;
  };
  if (scene_file.empty() && images.empty() && !devices.fromPlugin())
    return usage("expected a frame source: --scene, --devices with --device-config, or --images");
  if (!images.empty() && !validSequencePattern(images))
    return usage("--images '" + semvs::echoed(images) +
                 "': expected a pattern with exactly one integer conversion such as %04d");
  std::optional<cv::Rect> rect_option;
  if (!template_text.empty() && !(rect_option = parseRect(template_text)))
    return usage("--template '" + semvs::echoed(template_text) + "': expected x,y,w,h (four integers)");
  if (!focus_curve_file.empty() && !depth) return usage("--focus-curve: needs --depth");
  if (depth && !images.empty() && focus_curve_file.empty())
    return usage("--depth with --images: needs --focus-curve (no microscope to sweep)");
  if (depth && devices.fromPlugin() && focus_curve_file.empty() && !app.count("--dof"))
    return usage("--depth with --devices: needs --dof (the sweep's range and the wobble)");
  if (app.count("--frame-period") && images.empty()) return usage("--frame-period: only with --images");
  semvs::SampleMotion motion;
  try {
    motion = semvs::parseSampleMotion(motion_text);
  } catch (const Error& e) {
    return usage(std::string("--motion: ") + e.what());
  }

  return semvs::cli::run(kProgram, [&]() -> int {
    semvs::OutputSet outputs;
    std::optional<semvs::Scene> scene;
    if (!scene_file.empty()) {
      scene = semvs::loadScene(scene_file);
      semvs::cli::declareSceneInputs(outputs, scene_file, *scene);
    }
    semvs::cli::declareDeviceInputs(outputs, devices);
    if (!camera_file.empty()) outputs.addInput(camera_file, "--camera");
    if (!focus_curve_file.empty()) outputs.addInput(focus_curve_file, "--focus-curve");
    // The sequence: its first index and the frames in it (up to --frames after the first).
    int first_index = 0, sequence_frames = 0;
    if (!images.empty()) {
      namespace fs = std::filesystem;
      if (!fs::exists(sequencePath(images, 0))) first_index = 1;
      const int limit = frames > 0 ? frames + 1 : 100001;
      while (sequence_frames < limit && fs::exists(sequencePath(images, first_index + sequence_frames))) {
        outputs.addInput(sequencePath(images, first_index + sequence_frames), "--images");
        ++sequence_frames;
      }
      if (sequence_frames < 2)
        throw UsageError("--images '" + semvs::echoed(images) + "': expected at least two frames, found " +
                         std::to_string(sequence_frames) + " (from index 0 or 1)");
    }
    outputs.addOutput(csv_out, "--output");
    if (!json_out.empty()) outputs.addOutput(json_out, "--json");
    if (!plot_out.empty()) outputs.addImageOutput(plot_out, "--plot");
    outputs.check();
    const semvs::FocusCurveFit file_fit =
        focus_curve_file.empty() ? semvs::FocusCurveFit{} : loadFocusCurve(focus_curve_file);
    std::optional<semvs::CameraModel> file_camera;
    if (!camera_file.empty()) {
      file_camera = semvs::loadCameraModel(camera_file);
      if (file_camera->kind != semvs::CameraModelKind::kParallel)
        throw UsageError(camera_file + ": a perspective camera; the partial pose needs the parallel model");
    }

    semvs::Simulation sim;
    semvs::LoadedDevices lab;
    if (devices.fromPlugin())
      lab = semvs::cli::openDevices(devices);
    else if (scene)
      sim = semvs::makeSimulation(*scene);
    semvs::Microscope* sem = lab.microscope ? lab.microscope.get() : sim.sem.get();
    if (sim.stage) {
      if (const semvs::Status st = motion.check(sim.stage->limits(), sem->frameTime()); !st)
        throw UsageError("--motion '" + semvs::echoed(motion_text) + "': " + st.message());
    }
    std::optional<semvs::cli::InterruptibleMicroscope> interruptible;
    std::unique_ptr<semvs::MovingSampleMicroscope> moving;
    if (sem) {
      interruptible.emplace(*sem);
      if (sim.sem)
        moving =
            std::make_unique<semvs::MovingSampleMicroscope>(*interruptible, *sim.stage, motion, sim.clock);
    }
    semvs::Microscope* microscope =
        moving ? static_cast<semvs::Microscope*>(moving.get())
               : (interruptible ? static_cast<semvs::Microscope*>(&*interruptible) : nullptr);
    semvs::Stage* stage = sim.stage ? sim.stage.get() : lab.stage.get();
    const semvs::cli::OnInterrupt stop_stage("before the tracking started", [stage] {
      if (stage) stage->stop();
    });

    // The frame source. A microscope's frame comes with its times; an image's time is its index times
    // --frame-period.
    int next_image = 0;
    auto acquire = [&](semvs::Frame* frame) -> semvs::Status {
      if (microscope) return microscope->acquire(frame);
      // As InterruptibleMicroscope's acquire(): the loop ends with "stopped by request" at the next frame.
      if (semvs::cli::interrupted()) return semvs::cli::interruptedStatus();
      const cv::Mat image = semvs::readInputImage(sequencePath(images, first_index + next_image),
                                                  cv::IMREAD_GRAYSCALE, "--images");
      frame->image.resize(image.rows, image.cols);
      for (int r = 0; r < image.rows; ++r) std::copy_n(image.ptr<uchar>(r), image.cols, frame->image[r]);
      frame->scan_start = frame->timestamp = next_image * frame_period;
      frame->working_distance = NAN;
      ++next_image;
      return semvs::Status();
    };
    const int width = sem ? static_cast<int>(sem->width()) : 0,
              height = sem ? static_cast<int>(sem->height()) : 0;
    auto rectFor = [&](int w, int h) {
      const cv::Rect r = rect_option ? *rect_option : defaultTemplate(w, h);
      checkTemplateRect(r, w, h, template_text.empty() ? "default" : template_text);
      return r;
    };
    cv::Rect rect = sem ? rectFor(width, height) : cv::Rect();

    // Depth: the focus curve, from the file or from a sweep of the template at rest (+-4 DOF in DOF/4 steps),
    // the working distance then set back.
    const double dof = app.count("--dof") ? dof_option : (scene ? scene->sem.depthOfField() : 0.0);
    semvs::FocusCurveFit fit = file_fit;
    semvs::AutofocusStop stop = semvs::AutofocusStop::kFinished;
    semvs::Status fault;
    double w0 = sem ? sem->workingDistance() : NAN;
    if (depth && focus_curve_file.empty()) {
      std::vector<double> w, g;
      semvs::Frame frame;
      for (int i = -16; i <= 16; ++i) {
        semvs::Status st = interruptible->setWorkingDistance(w0 + i * dof / 4);
        if (st) st = interruptible->acquire(&frame);
        if (!st) {
          interruptible->setWorkingDistance(w0);
          semvs::cli::checkInterrupted("during the focus sweep");
          throw Error("focus sweep: " + st.toString());
        }
        w.push_back(frame.working_distance);
        g.push_back(semvs::gradientEnergy(semvs::asMat(frame.image), rect));
        semvs::cli::progress(kProgram, i + 17, 33, "focus sweep");
      }
      if (const semvs::Status st = interruptible->setWorkingDistance(w0); !st)
        throw Error("focus sweep: setting the working distance back: " + st.toString());
      fit = semvs::fitFocusCurve(w, g);
    }
    std::optional<semvs::ParticleFilterDepth> filter;
    if (depth) {
      semvs::DepthFilterOptions o;
      o.initial_depth = fit.peak;
      o.initial_range = dof > 0 ? dof : 100e-6;
      filter.emplace(semvs::DepthObservationModel::fromFit(fit), o);
      if (!sem) w0 = fit.peak;  // an image sequence: scanned where the sweep found the focus (no wobble)
    }
    const double wobble = sem && depth ? dof / 4 : 0.0;

    // The first frame: the template.
    semvs::Frame frame;
    if (microscope && depth) microscope->setWorkingDistance(w0);
    if (const semvs::Status st = acquire(&frame); !st) {
      semvs::cli::checkInterrupted("at the first frame");
      throw Error("the first frame: " + st.toString());
    }
    const cv::Mat first = semvs::asMat(frame.image).clone();
    if (std::string why; semvs::frameLost(first, semvs::FrameCheckOptions{}, &why))
      throw Error("the first frame: " + why + ": no template to take");
    if (!sem) rect = rectFor(first.cols, first.rows);
    semvs::TemplateTrackerOptions tracker_options;
    tracker_options.estimate_blur = !no_blur;
    semvs::TemplateTracker tracker(tracker_options);
    tracker.initialize(first, rect);
    const Eigen::Vector2d c0 = tracker.templateCentre();
    const Eigen::Vector2d centre(0.5 * (first.cols - 1), 0.5 * (first.rows - 1));
    std::optional<semvs::ParallelProjection> camera;
    if (file_camera) {
      if (file_camera->width != static_cast<unsigned>(first.cols) ||
          file_camera->height != static_cast<unsigned>(first.rows))
        throw UsageError(camera_file + ": the camera is for " + std::to_string(file_camera->width) + "x" +
                         std::to_string(file_camera->height) + " frames, these are " +
                         std::to_string(first.cols) + "x" + std::to_string(first.rows));
      camera = file_camera->parallel();
    } else if (sim.sem) {
      camera = semvs::ParallelProjection(scene->sem.pxPerMetre(), scene->sem.pyPerMetre(), sim.sem->u0(),
                                         sim.sem->v0());
    } else if (sem) {
      camera =
          semvs::ParallelProjection(1 / sem->pixelSizeX(), 1 / sem->pixelSizeY(), centre.x(), centre.y());
    }
    std::optional<semvs::PartialPoseEstimator> estimator;
    if (camera) estimator.emplace(*camera, c0, Eigen::Vector2d(rect.width, rect.height));
    std::optional<SimTruth> truth;
    if (sim.sem && scene->sem.projection == semvs::CameraModelKind::kParallel) {
      truth.emplace();
      truth->sem = sim.sem.get();
      truth->camera = semvs::ParallelProjection(scene->sem.pxPerMetre(), scene->sem.pyPerMetre(),
                                                sim.sem->u0(), sim.sem->v0());
      truth->initialize(frame, rect);
    }

    const int total = microscope ? (frames > 0 ? frames : 100) : sequence_frames - 1;
    std::vector<Row> rows;
    int lost_frames = 0, reacquisitions = 0;
    double t_prev = 0;
    auto finishRow = [&](Row& row, const semvs::Frame& f, const cv::Mat& image) {
      row.t = 0.5 * (f.scan_start + f.timestamp);
      if (estimator) {
        row.pose = estimator->estimate(row.r);
      } else {
        row.pose.X = row.pose.Y = NAN;  // no camera: the angle alone, from the warp
        row.pose.theta_z_deg = row.r.warp.theta / kDeg;
        row.pose.covariance.setConstant(NAN);
        row.pose.covariance(2, 2) = row.r.covariance(0, 0) / (kDeg * kDeg);
      }
      if (truth) {
        row.truth = row.frame == 0 ? semvs::TemplateWarp{} : truth->warp(f);
        if (estimator) row.truth_pose = estimator->estimate(row.truth, Eigen::Matrix<double, 5, 5>::Zero());
        row.truth_z = sim.sem->sampleFocusDistance(row.t);
      }
      if (filter) {
        row.wd = microscope ? f.working_distance : w0;
        const semvs::DepthEstimate e = filter->update(templateSharpness(image, rect, row.r.warp), row.wd,
                                                      row.frame == 0 ? 0.0 : row.t - t_prev);
        row.z = e.depth, row.z_std = e.depth_std;
      }
      t_prev = row.t;
    };
    {
      Row row;
      row.r.status = semvs::TrackStatus::kTracked;
      row.r.confidence = 1;
      finishRow(row, frame, first);
      rows.push_back(row);
    }
    // Re-acquisition of a lost frame: where the whole frame registers against the first, then the tracker
    // from there. If that fails too, the tracker goes on from its last good warp.
    semvs::TemplateWarp last_warp;
    double last_sigma = 0;
    auto reacquire = [&](const cv::Mat& image, semvs::TrackResult* result) {
      try {
        const semvs::CoarseRegistration reg = semvs::registerCoarse(image, first, centre.x(), centre.y());
        tracker.reset(warpFromCoarse(reg, centre, c0));
        const semvs::TrackResult again = tracker.track(image);
        if (again.ok()) {
          *result = again;
          return true;
        }
      } catch (const Error&) {  // a frame the registration cannot use (blank): still lost
      }
      tracker.reset(last_warp, last_sigma);
      return false;
    };
    for (int k = 1; k <= total; ++k) {
      if (microscope && depth) {
        if (const semvs::Status st = microscope->setWorkingDistance(w0 + (k % 2 ? -wobble : wobble)); !st) {
          stop = semvs::AutofocusStop::kSetFailed, fault = st;
          break;
        }
      }
      if (const semvs::Status st = acquire(&frame); !st) {
        fault = st;
        stop = st.code() == semvs::StatusCode::kStopped   ? semvs::AutofocusStop::kStopped
               : moving && !moving->stageStatus()         ? semvs::AutofocusStop::kStageFault
               : st.code() == semvs::StatusCode::kTimeout ? semvs::AutofocusStop::kFrameTimeout
                                                          : semvs::AutofocusStop::kAcquireFailed;
        break;
      }
      const cv::Mat image = semvs::asMat(frame.image);
      if (image.size() != first.size())
        throw Error("frame " + std::to_string(k) + " is " + std::to_string(image.cols) + "x" +
                    std::to_string(image.rows) + ", the first was " + std::to_string(first.cols) + "x" +
                    std::to_string(first.rows));
      Row row;
      row.frame = k;
      // A blank or saturated frame is no measurement: the tracker would read it as an extreme blur.
      if (semvs::frameLost(image, semvs::FrameCheckOptions{}, &row.blank)) {
        row.r.warp = last_warp, row.r.sigma_px = last_sigma;
        row.r.status = semvs::TrackStatus::kLost;
      } else {
        row.r = tracker.track(image);
        if (!row.r.ok()) row.reacquired = reacquire(image, &row.r);
      }
      reacquisitions += row.reacquired;
      row.lost = !row.r.ok();
      lost_frames += row.lost;
      if (!row.lost) last_warp = row.r.warp, last_sigma = row.r.sigma_px;
      finishRow(row, frame, image);
      rows.push_back(row);
      semvs::cli::progress(kProgram, k, total, "frame");
    }
    if (stage && moving) stage->stop();
    if (microscope && depth) microscope->setWorkingDistance(w0);
    semvs::cli::checkInterrupted(std::string("tracking: ") + semvs::toString(stop) + " after " +
                                 std::to_string(rows.size() - 1) + " frames" +
                                 (stage ? "; stage stopped" : ""));

    nlohmann::json out;
    out["source"] = microscope ? (sim.sem ? "scene" : "devices") : "images";
    if (scene) out["scene"] = scene_file;
    if (!images.empty()) out["images"] = images;
    out["motion"] = motion.toString();
    out["template"] = {rect.x, rect.y, rect.width, rect.height};
    out["frames"] = static_cast<int>(rows.size()) - 1;
    out["lost_frames"] = lost_frames;
    out["reacquisitions"] = reacquisitions;
    out["stop_reason"] = semvs::toString(stop);
    if (!fault.isOk()) out["status"] = fault.toString();
    if (depth) {
      out["focus_curve"] = fit.summary();
      out["depth_of_field_m"] = dof;
      out["wobble_m"] = wobble;
    }
    if (truth && rows.size() > 1) {
      double se_x = 0, se_y = 0, se_r = 0, se_z = 0;
      int n = 0;
      for (const Row& w : rows) {
        if (w.frame == 0 || w.lost) continue;
        se_x += std::pow(w.pose.X - w.truth_pose.X, 2), se_y += std::pow(w.pose.Y - w.truth_pose.Y, 2);
        se_r += std::pow(w.pose.theta_z_deg - w.truth_pose.theta_z_deg, 2);
        if (depth) se_z += std::pow(w.z - w.truth_z, 2);
        ++n;
      }
      if (n > 0) {
        out["rms_X_m"] = std::sqrt(se_x / n), out["rms_Y_m"] = std::sqrt(se_y / n);
        out["rms_theta_z_deg"] = std::sqrt(se_r / n);
        if (depth) out["rms_Z_m"] = std::sqrt(se_z / n);
      }
    }
    writeCsv(outputs, csv_out, rows, depth, truth.has_value());
    if (!json_out.empty()) outputs.stage(json_out, out.dump(2) + "\n");
    if (!plot_out.empty()) writePlot(outputs, plot_out, rows, depth, truth.has_value());
    semvs::cli::checkInterrupted("while writing the outputs");
    outputs.commit();

    std::printf("%s: %d frames, %d lost, %d re-acquired, %s\n", kProgram, static_cast<int>(rows.size()) - 1,
                lost_frames, reacquisitions, semvs::toString(stop));
    if (out.contains("rms_X_m"))
      std::printf("  against the simulator: X rms %.3g m, Y rms %.3g m, theta_z rms %.3g deg\n",
                  out["rms_X_m"].get<double>(), out["rms_Y_m"].get<double>(),
                  out["rms_theta_z_deg"].get<double>());
    return fault.isOk() ? semvs::cli::kExitOk : semvs::cli::kExitFailure;
  });
}
