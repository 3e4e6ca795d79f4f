// semvs-track: the defocus-aware template tracker (tracking/template_tracker.hpp) as a lab tool. Frames come
// from the simulated SEM of a scene (optionally on a moving sample), from a device plugin, or from an image
// sequence; per frame it writes the warp, the relative blur, the partial pose (x, y, rz) with its std,
// with --dof 6 also the tilts of a planar sample (tracking/planar_pose_tracker.hpp), and with --depth the
// sample's depth from the particle filter (tracking/particle_filter_depth.hpp). A lost frame is re-acquired
// with the coarse registration of the whole frame against the first one. Under --scene the simulator's
// ground truth is written beside the estimate (docs/tracking.md, "semvs-track").
#include "cli.hpp"
#include "devices.hpp"
#include "interrupt.hpp"

#include "semvs/autofocus/autofocus_result.hpp"
#include "semvs/calibration/camera_file.hpp"
#include "semvs/control/coarse_registration.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sample_motion.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"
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
#include "semvs/tracking/planar_pose_tracker.hpp"
#include "semvs/tracking/template_tracker.hpp"

#include <glob.h>
#include <visp3/core/vpPoseVector.h>
#include <visp3/core/vpRxyzVector.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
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

// The process's CPU time, ms: the tracking's cost on a machine other work shares (the wall time then
// counts the waits for a core).
double processCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

bool isGlob(const std::string& pattern) {
  return pattern.find_first_of("*?[") != std::string::npos;
}

// The frames of --images: a glob's regular files in name order, or a printf pattern's from index 0 (or 1
// if there is no 0) to the first missing index; at most `limit`.
std::vector<std::string> listImages(const std::string& pattern, int limit) {
  namespace fs = std::filesystem;
  std::vector<std::string> paths;
  if (isGlob(pattern)) {
    glob_t g{};
    const int rc = ::glob(pattern.c_str(), GLOB_ERR, nullptr, &g);
    for (size_t i = 0; rc == 0 && i < g.gl_pathc && static_cast<int>(paths.size()) < limit; ++i)
      if (fs::is_regular_file(g.gl_pathv[i])) paths.emplace_back(g.gl_pathv[i]);  // glob sorts the names
    globfree(&g);
    return paths;
  }
  const int first = fs::exists(sequencePath(pattern, 0)) ? 0 : 1;
  while (static_cast<int>(paths.size()) < limit &&
         fs::exists(sequencePath(pattern, first + static_cast<int>(paths.size()))))
    paths.push_back(sequencePath(pattern, first + static_cast<int>(paths.size())));
  return paths;
}

// --init-pose FILE: ViSP's .pos, the sample's pose in the SEM frame as tx ty tz (m) tux tuy tuz (rad).
vpHomogeneousMatrix loadPoseFile(const std::string& path) {
  std::istringstream in(semvs::readInputFile(path, semvs::kMaxTextFileBytes, "initial pose"));
  vpPoseVector p;
  for (int i = 0; i < 6; ++i) {
    std::string word;
    char* end = nullptr;
    if (!(in >> word) || (p[i] = std::strtod(word.c_str(), &end), *end != '\0') || !std::isfinite(p[i]))
      throw Error(
          path + ": expected six finite numbers tx ty tz tux tuy tuz (ViSP .pos: metres, radians), " +
          (word.empty() ? std::string("found ") + std::to_string(i) : "got '" + semvs::echoed(word) + "'"));
  }
  if (std::string more; in >> more)
    throw Error(path + ": expected six numbers (ViSP .pos), found more: '" + semvs::echoed(more) + "'");
  return vpHomogeneousMatrix(p);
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

// The centred half of the frame: half its width and half its height.
cv::Rect defaultTemplate(int width, int height) {
  const int w = std::max(8, width / 2), h = std::max(8, height / 2);
  return {(width - w) / 2, (height - h) / 2, w, h};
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

// The 6-DoF pose relative to the first frame: the sample origin's displacement in the SEM frame and the
// rotation R R0^T as x-y-z angles (the 6-DoF columns; estimate and truth alike).
struct RelativePose {
  double x = NAN, y = NAN, rx = NAN, ry = NAN, rz = NAN;  // m, deg
};
RelativePose relativePose(const vpHomogeneousMatrix& cMo, const vpHomogeneousMatrix& cMo0) {
  const vpRxyzVector r(cMo.getRotationMatrix() * cMo0.getRotationMatrix().inverse());
  return {cMo[0][3] - cMo0[0][3], cMo[1][3] - cMo0[1][3], r[0] / kDeg, r[1] / kDeg, r[2] / kDeg};
}

struct Row {
  int frame = 0;
  double t = 0;
  semvs::TrackResult r;
  bool lost = false, reacquired = false;
  std::string blank;  // why the frame holds no texture (blank, saturated); "" when it was tracked
  semvs::PartialPose pose;
  double wd = NAN, z = NAN, z_std = NAN;
  double ms = 0, cpu_ms = 0;  // the tracking's wall and CPU time for this frame (not the scan)
  // --dof 6: the planar tracker's final result, relative to the first frame, with its std (m, deg).
  bool six_done = false;
  RelativePose six, six_std;
  bool tilts_held = true;
  semvs::TemplateWarp truth;
  semvs::PartialPose truth_pose;
  double truth_z = NAN, truth_sigma = NAN;
  RelativePose truth_six;
};

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

std::string statusOf(const Row& w) {
  if (w.frame == 0) return "template";
  if (!w.blank.empty()) return "no texture";
  return w.lost && w.r.ok() ? "lost (6-DoF fit)" : toString(w.r.status);
}

struct CsvColumns {
  bool depth = false, six = false, truth = false, truth_depth = false;
};

// The columns of docs/tracking.md: the documented first thirteen, then the std, the 6-DoF and the truth.
void writeCsv(semvs::OutputSet& outputs, const std::string& path, const std::vector<Row>& rows,
              const CsvColumns& c) {
  std::ostringstream out;
  out << "frame,time_s,tx_px,ty_px,theta_deg,sigma_px,x_m,y_m,rz_deg,z_m,z_std_m,confidence,status,lost,"
         "reacquired,tx_std_px,ty_std_px,theta_std_deg,sigma_std_px,x_std_m,y_std_m,rz_std_deg";
  if (c.depth) out << ",working_distance_m";
  if (c.six) out << ",rx_deg,ry_deg,rx_std_deg,ry_std_deg,tilts_held";
  if (c.truth) out << ",true_tx_px,true_ty_px,true_theta_deg,true_sigma_px,true_x_m,true_y_m,true_rz_deg";
  if (c.truth && c.six) out << ",true_rx_deg,true_ry_deg";
  if (c.truth_depth) out << ",true_z_m";
  out << "\n";
  using semvs::TrackResult;
  for (const Row& w : rows) {
    const auto& C = w.r.covariance;
    const auto& P = w.pose.covariance;
    // --dof 6 reports the planar tracker's x, y, rz; --dof 4 the partial pose's.
    const double x = c.six ? w.six.x : w.pose.X, y = c.six ? w.six.y : w.pose.Y,
                 rz = c.six ? w.six.rz : w.pose.theta_z_deg;
    const double x_std = c.six ? w.six_std.x : std::sqrt(P(0, 0)),
                 y_std = c.six ? w.six_std.y : std::sqrt(P(1, 1)),
                 rz_std = c.six ? w.six_std.rz : std::sqrt(P(2, 2));
    out << w.frame << "," << fmt("%.6f", w.t) << "," << fmt("%.5f", w.r.warp.tx) << ","
        << fmt("%.5f", w.r.warp.ty) << "," << fmt("%.6f", w.r.warp.theta / kDeg) << ","
        << fmt("%.4f", w.r.sigma_px) << "," << fmt("%.6e", x) << "," << fmt("%.6e", y) << ","
        << fmt("%.6f", rz) << "," << fmt("%.9e", w.z) << "," << fmt("%.3e", w.z_std) << ","
        << fmt("%.4f", w.r.confidence) << "," << statusOf(w) << "," << w.lost << "," << w.reacquired << ","
        << fmt("%.3e", std::sqrt(C(TrackResult::kTx, TrackResult::kTx))) << ","
        << fmt("%.3e", std::sqrt(C(TrackResult::kTy, TrackResult::kTy))) << ","
        << fmt("%.3e", std::sqrt(C(TrackResult::kTheta, TrackResult::kTheta)) / kDeg) << ","
        << fmt("%.3e", w.r.sigma_std_px) << "," << fmt("%.3e", x_std) << "," << fmt("%.3e", y_std) << ","
        << fmt("%.3e", rz_std);
    if (c.depth) out << "," << fmt("%.9e", w.wd);
    if (c.six)
      out << "," << fmt("%.6f", w.six.rx) << "," << fmt("%.6f", w.six.ry) << "," << fmt("%.3e", w.six_std.rx)
          << "," << fmt("%.3e", w.six_std.ry) << "," << w.tilts_held;
    if (c.truth) {
      const double tx = c.six ? w.truth_six.x : w.truth_pose.X, ty = c.six ? w.truth_six.y : w.truth_pose.Y,
                   trz = c.six ? w.truth_six.rz : w.truth_pose.theta_z_deg;
      out << "," << fmt("%.5f", w.truth.tx) << "," << fmt("%.5f", w.truth.ty) << ","
          << fmt("%.6f", w.truth.theta / kDeg) << "," << fmt("%.4f", w.truth_sigma) << "," << fmt("%.6e", tx)
          << "," << fmt("%.6e", ty) << "," << fmt("%.6f", trz);
    }
    if (c.truth && c.six) out << "," << fmt("%.6f", w.truth_six.rx) << "," << fmt("%.6f", w.truth_six.ry);
    if (c.truth_depth) out << "," << fmt("%.9e", w.truth_z);
    out << "\n";
  }
  outputs.stage(path, out.str());
}

// One plotted quantity: its value and its truth per row (nan: none).
struct Panel {
  std::string name, unit;
  std::function<double(const Row&)> value, true_value;
};

// x, y (um), rz (deg), with --dof 6 rx, ry (deg), and Z (um, from its first value).
std::vector<Panel> panelsFor(const std::vector<Row>& rows, const CsvColumns& c) {
  const bool six = c.six;
  std::vector<Panel> panels = {
      {"x", "um", [six](const Row& w) { return (six ? w.six.x : w.pose.X) * 1e6; },
       [six](const Row& w) { return (six ? w.truth_six.x : w.truth_pose.X) * 1e6; }},
      {"y", "um", [six](const Row& w) { return (six ? w.six.y : w.pose.Y) * 1e6; },
       [six](const Row& w) { return (six ? w.truth_six.y : w.truth_pose.Y) * 1e6; }},
      {"rz", "deg", [six](const Row& w) { return six ? w.six.rz : w.pose.theta_z_deg; },
       [six](const Row& w) { return six ? w.truth_six.rz : w.truth_pose.theta_z_deg; }}};
  if (six) {
    panels.push_back(
        {"rx", "deg", [](const Row& w) { return w.six.rx; }, [](const Row& w) { return w.truth_six.rx; }});
    panels.push_back(
        {"ry", "deg", [](const Row& w) { return w.six.ry; }, [](const Row& w) { return w.truth_six.ry; }});
  }
  if (c.depth) {
    const double z0 = rows.empty() ? 0.0 : rows.front().z;
    const double tz0 = rows.empty() ? 0.0 : rows.front().truth_z;
    panels.push_back({"Z - Z(0)", "um", [z0](const Row& w) { return (w.z - z0) * 1e6; },
                      [z0, tz0](const Row& w) { return (w.truth_z - tz0) * 1e6; }});
  }
  return panels;
}

// The panels stacked, against time: the estimate, the truth (if any) and the lost frames as points; with
// `errors` the estimate minus the truth instead.
cv::Mat stackedPlot(const std::vector<Row>& rows, const std::vector<Panel>& panels, bool truth, bool errors) {
  std::vector<cv::Mat> images;
  for (const Panel& p : panels) {
    semvs::PlotSeries est{p.name + (errors ? " error" : " tracked"), {}, {}}, gt{p.name + " true", {}, {}};
    semvs::PlotSeries lost{"lost frames", {}, {}};
    lost.markers = true;
    lost.line = false;
    double last = 0;  // a lost frame without a value is marked at the last value plotted
    for (const Row& w : rows) {
      const double v = errors ? p.value(w) - p.true_value(w) : p.value(w);
      if (w.lost) {
        lost.x.push_back(w.t), lost.y.push_back(std::isfinite(v) ? v : last);
        continue;
      }
      if (!std::isfinite(v)) continue;
      last = v;
      est.x.push_back(w.t), est.y.push_back(v);
      if (truth && !errors) gt.x.push_back(w.t), gt.y.push_back(p.true_value(w));
    }
    std::vector<semvs::PlotSeries> series{est};
    if (truth && !errors) series.push_back(gt);
    if (!lost.x.empty()) series.push_back(lost);
    semvs::PlotOptions o;
    o.title = p.name + (errors ? " error against the simulator's truth" : " against time") +
              (truth && !errors ? " (simulator's ground truth)" : "");
    o.x_label = "time (s)";
    o.y_label = p.unit;
    o.height = 360;
    if (errors) o.h_lines = {0.0};
    images.push_back(semvs::renderPlot(series, o));
  }
  cv::Mat stacked;
  cv::vconcat(images, stacked);
  return stacked;
}

// The depth from the particle filter with its +-1 std band, and the truth when there is one.
void depthPlot(semvs::OutputSet& outputs, const std::string& path, const std::vector<Row>& rows, bool truth) {
  semvs::PlotSeries z{"Z (particle filter)", {}, {}}, lo{"Z - std", {}, {}}, hi{"Z + std", {}, {}},
      gt{"Z true", {}, {}};
  lo.color = hi.color = cv::Scalar(200, 200, 200);
  for (const Row& w : rows) {
    if (!std::isfinite(w.z)) continue;
    z.x.push_back(w.t), z.y.push_back(w.z * 1e6);
    lo.x.push_back(w.t), lo.y.push_back((w.z - w.z_std) * 1e6);
    hi.x.push_back(w.t), hi.y.push_back((w.z + w.z_std) * 1e6);
    if (truth) gt.x.push_back(w.t), gt.y.push_back(w.truth_z * 1e6);
  }
  std::vector<semvs::PlotSeries> series{lo, hi, z};
  if (truth) series.push_back(gt);
  semvs::PlotOptions o;
  o.title = "depth (focus distance) with its std";
  o.x_label = "time (s)";
  o.y_label = "um";
  semvs::savePlot(outputs, path, series, o);
}

// What --plots DIR holds.
std::vector<std::string> plotFiles(const CsvColumns& c) {
  std::vector<std::string> files{"trajectory.png"};
  if (c.truth) files.push_back("errors.png");
  if (c.depth) files.push_back("depth.png");
  return files;
}

void writePlots(semvs::OutputSet& outputs, const std::string& plot_file, const std::string& plots_dir,
                const std::vector<Row>& rows, const CsvColumns& c) {
  const std::vector<Panel> panels = panelsFor(rows, c);
  if (!plot_file.empty()) outputs.stageImage(plot_file, stackedPlot(rows, panels, c.truth, false));
  if (plots_dir.empty()) return;
  outputs.stageImage(plots_dir + "/trajectory.png", stackedPlot(rows, panels, c.truth, false));
  if (c.truth) outputs.stageImage(plots_dir + "/errors.png", stackedPlot(rows, panels, true, true));
  if (c.depth) depthPlot(outputs, plots_dir + "/depth.png", rows, c.truth_depth);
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

// The JSON's errors against the simulator's truth, over the frames tracked (docs/tracking.md).
void addTruthErrors(nlohmann::json& out, const std::vector<Row>& rows, const CsvColumns& c) {
  double se_t = 0, max_t = 0, se_r = 0, se_s = 0, se_x = 0, se_y = 0, se_rz = 0, se_z = 0, se_rx = 0,
         se_ry = 0;
  int n = 0, n_sigma = 0, n_six = 0;
  for (const Row& w : rows) {
    if (w.frame == 0 || w.lost) continue;
    ++n;
    const double et = std::hypot(w.r.warp.tx - w.truth.tx, w.r.warp.ty - w.truth.ty);
    se_t += et * et, max_t = std::max(max_t, et);
    se_r += std::pow((w.r.warp.theta - w.truth.theta) / kDeg, 2);
    // Where the blur exceeds 0.5 px: below, the relative blur is not observable above the noise.
    if (std::abs(w.truth_sigma) > 0.5) se_s += std::pow(w.r.sigma_px - w.truth_sigma, 2), ++n_sigma;
    se_x += std::pow(w.pose.X - w.truth_pose.X, 2), se_y += std::pow(w.pose.Y - w.truth_pose.Y, 2);
    se_rz += std::pow(w.pose.theta_z_deg - w.truth_pose.theta_z_deg, 2);
    if (c.depth) se_z += std::pow(w.z - w.truth_z, 2);
    if (c.six && w.six_done) {
      se_rx += std::pow(w.six.rx - w.truth_six.rx, 2), se_ry += std::pow(w.six.ry - w.truth_six.ry, 2);
      ++n_six;
    }
  }
  if (n == 0) return;
  out["rms_translation_px"] = std::sqrt(se_t / n);
  out["max_translation_px"] = max_t;
  out["rms_rotation_deg"] = std::sqrt(se_r / n);
  out["rms_sigma_px"] = n_sigma ? nlohmann::json(std::sqrt(se_s / n_sigma)) : nlohmann::json();
  out["sigma_frames"] = n_sigma;
  out["rms_X_m"] = std::sqrt(se_x / n), out["rms_Y_m"] = std::sqrt(se_y / n);
  out["rms_theta_z_deg"] = std::sqrt(se_rz / n);
  if (c.depth) out["rms_depth_m"] = std::sqrt(se_z / n);
  if (c.six && n_six) {
    double sx = 0, sy = 0, srz = 0;
    for (const Row& w : rows)
      if (w.frame > 0 && !w.lost && w.six_done)
        sx += std::pow(w.six.x - w.truth_six.x, 2), sy += std::pow(w.six.y - w.truth_six.y, 2),
            srz += std::pow(w.six.rz - w.truth_six.rz, 2);
    out["six_dof"] = {{"rms_x_m", std::sqrt(sx / n_six)},       {"rms_y_m", std::sqrt(sy / n_six)},
                      {"rms_rx_deg", std::sqrt(se_rx / n_six)}, {"rms_ry_deg", std::sqrt(se_ry / n_six)},
                      {"rms_rz_deg", std::sqrt(srz / n_six)},   {"frames", n_six}};
  }
}

// A final result of the planar tracker into its frame's row (row_of: the row of each frame it was given,
// which skips the blank frames); a final fit that failed makes the row lost.
void storeFinal(std::vector<Row>& rows, const std::vector<int>& row_of, const semvs::PlanarPoseResult& f,
                const vpHomogeneousMatrix& cMo0) {
  if (f.frame <= 0 || f.frame >= static_cast<int>(row_of.size())) return;
  Row& w = rows[row_of[f.frame]];
  if (!f.ok()) {
    w.lost = true;
    return;
  }
  w.six_done = true;
  w.six = relativePose(f.cMo, cMo0);
  w.six_std = {std::sqrt(f.covariance(0, 0)), std::sqrt(f.covariance(1, 1)),
               std::sqrt(f.covariance(3, 3)) / kDeg, std::sqrt(f.covariance(4, 4)) / kDeg,
               std::sqrt(f.covariance(5, 5)) / kDeg};
  w.tilts_held = f.tilts_held;
  // Held tilts are the prediction's, not measured: no std (the covariance's rows are zero there).
  if (f.tilts_held) w.six_std.rx = w.six_std.ry = NAN;
}

// ---------------------------------------------------------------------------------------------------------
// The tool: the command line, then the run's files and frame source, the first frame's template, the frames
// and the outputs.

struct Options {
  std::string scene_file, motion_text = "none", images, camera_file, template_text, focus_curve_file;
  std::string csv_out, json_out, plot_out, plots_dir, dof_text = "4", init_pose_file;
  int frames = 0;
  bool depth = false, no_blur = false;
  double dof_option = 0, frame_period = 1;
  bool dof_option_given = false, frame_period_given = false;
  semvs::cli::DeviceOptions devices;
  // Set by usageError() from the text of the options.
  bool six = false;
  std::optional<cv::Rect> rect_option;
  semvs::SampleMotion motion;
};

// The options the frame sources exclude one another by.
struct SourceOptions {
  CLI::Option *scene = nullptr, *motion = nullptr, *images = nullptr;
};

SourceOptions addSourceOptions(CLI::App& app, Options* o) {
  SourceOptions s;
  s.scene = app.add_option("--scene", o->scene_file,
                           "scene file: the simulated SEM and stage "
                           "(YAML, docs/scene-file.md)")
                ->check(semvs::cli::inputFile("scene"));
  s.motion = app.add_option("--motion", o->motion_text,
                            "with --scene, the sample's motion during the run: none, "
                            "sine:axis=x,max_speed=10e-6,period=20, rotate:axis=z,speed_deg=2[,pivot=x;y;z], "
                            "ramp:axis=x|y|z|rz,speed=V (m/s, rz deg/s), or a sum of these joined by '+'");
  s.images =
      app.add_option("--images", o->images,
                     "an image sequence: a glob ('DIR/*.png', read in name order) or a printf pattern with "
                     "one integer conversion ('DIR/frame_%04d.png', read from index 0 or 1 to the first "
                     "missing index)")
          ->check(semvs::cli::nonEmptyPath());
  app.add_option("--camera", o->camera_file,
                 "the SEM camera model (a calib.yaml of semvs-calibrate or a ViSP camera XML, parallel; "
                 "docs/camera.md); default: the scene's, or the microscope's pixel size and image centre; "
                 "with --images and no --camera x and y are not given (nan)")
      ->check(semvs::cli::inputFile("camera"));
  app.add_option("--template", o->template_text,
                 "x,y,w,h: the template's rectangle in the first frame, pixels (default: the centred half "
                 "of the frame, half its width and half its height)");
  app.add_option("--frames", o->frames,
                 "frames to track after the first (default 100; images: all), at most "
                 "100000")
      ->check(CLI::Range(1, 100000));
  app.add_option("--dof", o->dof_text,
                 "4: x, y, rz and the relative blur (default); 6: also rx, ry of a planar sample "
                 "(tracking/planar_pose_tracker.hpp), which needs its pose in the first frame (--init-pose, "
                 "or the scene's)");
  app.add_option("--init-pose", o->init_pose_file,
                 "with --dof 6: the sample's pose in the SEM frame at the first frame, ViSP's .pos (tx ty tz "
                 "in m, tux tuy tuz in rad); default with --scene: the simulator's")
      ->check(semvs::cli::inputFile("initial pose"));
  return s;
}

void addDepthOptions(CLI::App& app, Options* o) {
  app.add_flag("--depth", o->depth,
               "estimate the depth Z by the particle filter: the focus curve from a sweep on the template at "
               "start (with a microscope) or from --focus-curve; the frames are then scanned with a focus "
               "wobble of DOF/4");
  app.add_flag(
      "--no-blur", o->no_blur,
      "register the warp alone (no relative blur parameter): for a focus that does not change, where "
      "the blur estimate only absorbs noise and what a rigid warp cannot model");
  app.add_option("--focus-curve", o->focus_curve_file,
                 "with --depth: a sweep as CSV 'working_distance_m,sharpness' per line, instead of sweeping "
                 "(required with --images)")
      ->check(semvs::cli::inputFile("focus curve"));
  app.add_option("--depth-of-field", o->dof_option,
                 "with --depth and --devices: the depth of field, metres (sets the sweep, +-4 DOF in DOF/4 "
                 "steps, the wobble and the prior); default with --scene: the scene's")
      ->check(semvs::cli::finiteIn(1e-9, 1e-2));
  app.add_option("--frame-period", o->frame_period, "with --images: seconds between frames (default 1)")
      ->check(semvs::cli::finiteIn(1e-6, 1e6));
}

void addOutputOptions(CLI::App& app, Options* o) {
  app.add_option("--log,--output", o->csv_out,
                 "the per-frame track as CSV (docs/tracking.md gives the columns)")
      ->check(semvs::cli::nonEmptyPath());
  app.add_option("--json", o->json_out, "the summary as JSON")->check(semvs::cli::nonEmptyPath());
  app.add_option("--plot", o->plot_out, "the trajectory's panels stacked against time, one PNG")
      ->check(semvs::cli::nonEmptyPath());
  app.add_option("--plots", o->plots_dir,
                 "a directory for trajectory.png, errors.png (with a scene) and depth.png (with --depth)")
      ->check(semvs::cli::nonEmptyPath());
}

// As semvs::cli::parse(): >= 0 the exit code (a usage error, --help), -1 to go on.
int parseCommandLine(int argc, char** argv, Options* o) {
  CLI::App app{
      "Tracks a template of the sample frame after frame: warp, relative blur, partial pose "
      "(x, y, rz), with --dof 6 the tilts of a planar sample, and with --depth the depth from the particle "
      "filter.",
      kProgram};
  const SourceOptions source = addSourceOptions(app, o);
  addDepthOptions(app, o);
  addOutputOptions(app, o);
  CLI::Option* devices_opt = semvs::cli::addDeviceOptions(app, &o->devices);
  source.scene->excludes(devices_opt)->excludes(source.images);
  source.images->excludes(devices_opt)->excludes(source.motion);
  devices_opt->excludes(source.motion);
  app.footer(
      "One frame source: --scene, --devices with --device-config, or --images. Outputs (docs/outputs.md): "
      "checked before the run and written together at its end, all or none.");
  const int parsed = semvs::cli::parse(app, argc, argv);
  o->dof_option_given = app.count("--depth-of-field") > 0;
  o->frame_period_given = app.count("--frame-period") > 0;
  return parsed;
}

// The options checked against one another, before any file is opened: the usage error's message, if any.
std::optional<std::string> usageError(Options* o) {
  if (o->scene_file.empty() && o->images.empty() && !o->devices.fromPlugin())
    return "expected a frame source: --scene, --devices with --device-config, or --images";
  if (!o->images.empty() && !isGlob(o->images) && !validSequencePattern(o->images))
    return "--images '" + semvs::echoed(o->images) +
           "': expected a glob such as 'DIR/*.png' or a pattern with exactly one integer conversion "
           "such as %04d";
  if (o->dof_text != "4" && o->dof_text != "6")
    return "--dof '" + semvs::echoed(o->dof_text) +
           "': expected 4 or 6 (the degrees of freedom; the depth of field is --depth-of-field)";
  o->six = o->dof_text == "6";
  if (!o->init_pose_file.empty() && !o->six) return "--init-pose: only with --dof 6";
  if (o->six && o->init_pose_file.empty() && o->scene_file.empty())
    return "--dof 6: needs --init-pose (the sample's pose in the first frame; its tilt makes rx and ry "
           "visible)";
  if (o->six && o->no_blur) return "--no-blur: only with --dof 4 (--dof 6 models no blur)";
  if (!o->template_text.empty() && !(o->rect_option = parseRect(o->template_text)))
    return "--template '" + semvs::echoed(o->template_text) + "': expected x,y,w,h (four integers)";
  if (!o->focus_curve_file.empty() && !o->depth) return "--focus-curve: needs --depth";
  if (o->depth && !o->images.empty() && o->focus_curve_file.empty())
    return "--depth with --images: needs --focus-curve (no microscope to sweep)";
  if (o->depth && o->devices.fromPlugin() && o->focus_curve_file.empty() && !o->dof_option_given)
    return "--depth with --devices: needs --depth-of-field (the sweep's range and the wobble)";
  if (o->frame_period_given && o->images.empty()) return "--frame-period: only with --images";
  try {
    o->motion = semvs::parseSampleMotion(o->motion_text);
  } catch (const Error& e) {
    return std::string("--motion: ") + e.what();
  }
  return std::nullopt;
}

// The run's files, frame source and focus curve. The members are declared in the order they are set up, so
// that they go in the reverse order when the run ends or throws (the devices after the stage's stop action
// is unregistered, the outputs' temporaries last).
struct Session {
  explicit Session(const Options& options) : o(options) {}

  const Options& o;
  semvs::OutputSet outputs;
  std::optional<semvs::Scene> scene;
  std::vector<std::string> sequence;  // --images
  CsvColumns columns;
  semvs::FocusCurveFit file_fit;
  std::optional<semvs::CameraModel> file_camera;
  std::optional<vpHomogeneousMatrix> file_pose;
  semvs::Simulation sim;
  semvs::LoadedDevices lab;
  semvs::Microscope* sem = nullptr;  // the simulated or the lab's; none with --images
  int total = 0;                     // the frames after the first
  std::optional<semvs::cli::InterruptibleMicroscope> interruptible;
  std::unique_ptr<semvs::MovingSampleMicroscope> moving;
  semvs::Microscope* microscope = nullptr;  // what the frames are scanned by: sem, wrapped
  semvs::Stage* stage = nullptr;
  std::optional<semvs::cli::OnInterrupt> stop_stage;
  int next_image = 0;
  cv::Rect rect;
  double dof = 0;  // the depth of field
  semvs::FocusCurveFit fit;
  double w0 = NAN;
  std::optional<semvs::ParticleFilterDepth> filter;
  double wobble = 0;

  void declareInputs();
  void declareOutputs();
  void loadInputFiles();
  void openFrameSource();
  void wrapMicroscope();
  semvs::Status acquire(semvs::Frame* frame);
  cv::Rect templateRect(int width, int height) const;
  void prepareDepth();
  semvs::FocusCurveFit sweepFocus();
};

void Session::declareInputs() {
  if (!o.scene_file.empty()) {
    scene = semvs::loadScene(o.scene_file);
    semvs::cli::declareSceneInputs(outputs, o.scene_file, *scene);
  }
  semvs::cli::declareDeviceInputs(outputs, o.devices);
  if (!o.camera_file.empty()) outputs.addInput(o.camera_file, "--camera");
  if (!o.focus_curve_file.empty()) outputs.addInput(o.focus_curve_file, "--focus-curve");
  if (!o.init_pose_file.empty()) outputs.addInput(o.init_pose_file, "--init-pose");
  // The sequence: up to --frames after the first.
  if (!o.images.empty()) {
    sequence = listImages(o.images, o.frames > 0 ? o.frames + 1 : 100001);
    for (const std::string& path : sequence) outputs.addInput(path, "--images");
    if (sequence.size() < 2)
      throw UsageError("--images '" + semvs::echoed(o.images) + "': expected at least two frames, found " +
                       std::to_string(sequence.size()) +
                       (isGlob(o.images) ? " regular files" : " (from index 0 or 1)"));
  }
}

void Session::declareOutputs() {
  columns = {o.depth, o.six, scene && scene->sem.projection == semvs::CameraModelKind::kParallel,
             scene.has_value() && o.depth};
  if (!o.csv_out.empty()) outputs.addOutput(o.csv_out, "--log");
  if (!o.json_out.empty()) outputs.addOutput(o.json_out, "--json");
  if (!o.plot_out.empty()) outputs.addImageOutput(o.plot_out, "--plot");
  if (!o.plots_dir.empty()) {
    outputs.addOutputDirectory(o.plots_dir, "--plots");
    for (const std::string& name : plotFiles(columns))
      outputs.addImageOutput(o.plots_dir + "/" + name, "--plots");
  }
  outputs.check();
}

void Session::loadInputFiles() {
  file_fit = o.focus_curve_file.empty() ? semvs::FocusCurveFit{} : loadFocusCurve(o.focus_curve_file);
  if (!o.camera_file.empty()) {
    file_camera = semvs::loadCameraModel(o.camera_file);
    if (file_camera->kind != semvs::CameraModelKind::kParallel)
      throw UsageError(o.camera_file + ": a perspective camera; the partial pose needs the parallel model");
  }
  if (!o.init_pose_file.empty()) file_pose = loadPoseFile(o.init_pose_file);
}

void Session::openFrameSource() {
  if (o.devices.fromPlugin())
    lab = semvs::cli::openDevices(o.devices);
  else if (scene)
    sim = semvs::makeSimulation(*scene);
  sem = lab.microscope ? lab.microscope.get() : sim.sem.get();
  total = sem ? (o.frames > 0 ? o.frames : 100) : static_cast<int>(sequence.size()) - 1;
  if (sim.stage) {
    const semvs::StagePose start = sim.stage->currentPose();
    if (const semvs::Status st =
            o.motion.check(sim.stage->limits(), sem->frameTime(), total * sem->frameTime(), &start);
        !st)
      throw UsageError("--motion '" + semvs::echoed(o.motion_text) + "': " + st.message());
  }
  if (o.six && sim.sem && scene->sem.projection != semvs::CameraModelKind::kParallel)
    throw UsageError(
        "--dof 6: the scene's projection is perspective; the planar tracker needs the parallel one");
  wrapMicroscope();
  rect = sem ? templateRect(static_cast<int>(sem->width()), static_cast<int>(sem->height())) : cv::Rect();
}

void Session::wrapMicroscope() {
  if (sem) {
    interruptible.emplace(*sem);
    if (sim.sem)
      moving =
          std::make_unique<semvs::MovingSampleMicroscope>(*interruptible, *sim.stage, o.motion, sim.clock);
  }
  microscope = moving ? static_cast<semvs::Microscope*>(moving.get())
                      : (interruptible ? static_cast<semvs::Microscope*>(&*interruptible) : nullptr);
  stage = sim.stage ? sim.stage.get() : lab.stage.get();
  stop_stage.emplace("before the tracking started", [stage = stage] {
    if (stage) stage->stop();
  });
}

// The frame source. A microscope's frame comes with its times; an image's time is its index times
// --frame-period.
semvs::Status Session::acquire(semvs::Frame* frame) {
  if (microscope) return microscope->acquire(frame);
  // As InterruptibleMicroscope's acquire(): the loop ends with "stopped by request" at the next frame.
  if (semvs::cli::interrupted()) return semvs::cli::interruptedStatus();
  const cv::Mat image = semvs::readInputImage(sequence[next_image], cv::IMREAD_GRAYSCALE, "--images");
  frame->image.resize(image.rows, image.cols);
  for (int r = 0; r < image.rows; ++r) std::copy_n(image.ptr<uchar>(r), image.cols, frame->image[r]);
  frame->scan_start = frame->timestamp = next_image * o.frame_period;
  frame->working_distance = NAN;
  ++next_image;
  return semvs::Status();
}

cv::Rect Session::templateRect(int width, int height) const {
  const cv::Rect r = o.rect_option ? *o.rect_option : defaultTemplate(width, height);
  checkTemplateRect(r, width, height, o.template_text.empty() ? "default" : o.template_text);
  return r;
}

void Session::prepareDepth() {
  dof = o.dof_option_given ? o.dof_option : (scene ? scene->sem.depthOfField() : 0.0);
  fit = file_fit;
  w0 = sem ? sem->workingDistance() : NAN;
  if (o.depth && o.focus_curve_file.empty()) fit = sweepFocus();
  if (o.depth) {
    semvs::DepthFilterOptions fo;
    fo.initial_depth = fit.peak;
    fo.initial_range = dof > 0 ? dof : 100e-6;
    filter.emplace(semvs::DepthObservationModel::fromFit(fit), fo);
    if (!sem) w0 = fit.peak;  // an image sequence: scanned where the sweep found the focus (no wobble)
  }
  wobble = sem && o.depth ? dof / 4 : 0.0;
}

// Depth: the focus curve from a sweep of the template at rest (+-4 DOF in DOF/4 steps), the working
// distance then set back.
semvs::FocusCurveFit Session::sweepFocus() {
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
  return semvs::fitFocusCurve(w, g);
}

// The template's centre c0 as TemplateTracker::initialize() (and so the planar tracker) sets it: the partial
// pose is about the point the trackers' warps are.
Eigen::Vector2d templateCentre(const cv::Rect& rect) {
  return Eigen::Vector2d(rect.x + 0.5 * (rect.width - 1), rect.y + 0.5 * (rect.height - 1));
}

// The frames tracked against the first: the trackers of the mode, the pose and the truth of each frame, and
// the rows of the outputs.
struct Tracking {
  explicit Tracking(Session& session) : s(session) {}

  Session& s;
  semvs::Frame frame;
  cv::Mat first;
  semvs::TemplateTrackerOptions tracker_options;
  // --dof 4 only: --dof 6 tracks with the planar tracker, which has a template tracker of its own.
  std::optional<semvs::TemplateTracker> tracker;
  Eigen::Vector2d c0, centre;
  std::optional<semvs::ParallelProjection> camera;
  std::optional<semvs::PartialPoseEstimator> estimator;
  std::optional<SimTruth> truth;
  std::unique_ptr<semvs::PlanarPoseTracker> planar;
  vpHomogeneousMatrix cMo0, true_cMo0;
  std::optional<semvs::BeamModel> beam;
  double sigma_template = 0;
  semvs::AutofocusStop stop = semvs::AutofocusStop::kFinished;
  semvs::Status fault;
  std::vector<Row> rows;
  std::vector<int> planar_rows{0};  // the row of each frame given to the planar tracker (1, 2, ...)
  int reacquisitions = 0;
  double t_prev = 0;
  semvs::TemplateWarp last_warp;
  double last_sigma = 0;

  void start();
  void takeFirstFrame();
  std::optional<semvs::ParallelProjection> metricCamera() const;
  void setUpPartialPose();
  semvs::CameraModel planarCamera() const;
  void setUpPlanar();
  void addTemplateRow();
  void finishRow(Row& row, const semvs::Frame& f, const cv::Mat& image);
  bool reacquire(const cv::Mat& image, semvs::TrackResult* result);
  void trackFrame(Row& row, const cv::Mat& image, const semvs::Frame& f);
  bool scanNext(int k);
  void addRow(int k, const cv::Mat& image);
  void trackFrames();
  void finish();
};

void Tracking::start() {
  takeFirstFrame();
  setUpPartialPose();
  if (s.o.six) setUpPlanar();
  // The simulator's relative blur between the template and a frame, signed as the tracker's sigma_px.
  if (s.sim.sem) {
    beam = semvs::beamModelFromSettings(s.sim.sem->settings());
    sigma_template = beam->sigmaPixels(s.sim.sem->focusError(0.5 * (frame.scan_start + frame.timestamp)));
  }
  addTemplateRow();
}

// The first frame: the template. With --dof 6 it is scanned before the motion starts
// (MovingSampleMicroscope starts it at its first scan): the planar tracker models the scan of the moving
// sample from a reference at rest. The rigid tracker of --dof 4 does better with a template sheared as
// the frames are (a sample moving at a constant velocity): it cannot model the shear.
void Tracking::takeFirstFrame() {
  if (s.microscope && s.o.depth) s.microscope->setWorkingDistance(s.w0);
  if (const semvs::Status st =
          s.o.six && s.interruptible ? s.interruptible->acquire(&frame) : s.acquire(&frame);
      !st) {
    semvs::cli::checkInterrupted("at the first frame");
    throw Error("the first frame: " + st.toString());
  }
  first = semvs::asMat(frame.image).clone();
  if (std::string why; semvs::frameLost(first, semvs::FrameCheckOptions{}, &why))
    throw Error("the first frame: " + why + ": no template to take");
  if (!s.sem) s.rect = s.templateRect(first.cols, first.rows);
}

// The partial pose's camera: --camera's, else the scene's, else the microscope's pixel size about the
// image centre; none for an image sequence without --camera.
std::optional<semvs::ParallelProjection> Tracking::metricCamera() const {
  if (s.file_camera) {
    if (s.file_camera->width != static_cast<unsigned>(first.cols) ||
        s.file_camera->height != static_cast<unsigned>(first.rows))
      throw UsageError(s.o.camera_file + ": the camera is for " + std::to_string(s.file_camera->width) + "x" +
                       std::to_string(s.file_camera->height) + " frames, these are " +
                       std::to_string(first.cols) + "x" + std::to_string(first.rows));
    return s.file_camera->parallel();
  }
  if (s.sim.sem)
    return semvs::ParallelProjection(s.scene->sem.pxPerMetre(), s.scene->sem.pyPerMetre(), s.sim.sem->u0(),
                                     s.sim.sem->v0());
  if (s.sem)
    return semvs::ParallelProjection(1 / s.sem->pixelSizeX(), 1 / s.sem->pixelSizeY(), centre.x(),
                                     centre.y());
  return std::nullopt;
}

void Tracking::setUpPartialPose() {
  tracker_options.estimate_blur = !s.o.no_blur;
  if (!s.o.six) {
    tracker.emplace(tracker_options);
    tracker->initialize(first, s.rect);
  }
  c0 = templateCentre(s.rect);
  centre = Eigen::Vector2d(0.5 * (first.cols - 1), 0.5 * (first.rows - 1));
  camera = metricCamera();
  if (camera) estimator.emplace(*camera, c0, Eigen::Vector2d(s.rect.width, s.rect.height));
  if (s.sim.sem && s.scene->sem.projection == semvs::CameraModelKind::kParallel) {
    truth.emplace();
    truth->sem = s.sim.sem.get();
    truth->camera = semvs::ParallelProjection(s.scene->sem.pxPerMetre(), s.scene->sem.pyPerMetre(),
                                              s.sim.sem->u0(), s.sim.sem->v0());
    truth->initialize(frame, s.rect);
  }
  if (s.sim.sem) true_cMo0 = s.sim.sem->imagedSamplePose(0.5 * (frame.scan_start + frame.timestamp));
}

semvs::CameraModel Tracking::planarCamera() const {
  semvs::CameraModel model;
  if (s.file_camera) {
    model = *s.file_camera;
  } else if (s.sim.sem) {
    model = s.sim.sem->parallelCamera();
  } else if (camera) {
    model.px = camera->px(), model.py = camera->py(), model.u0 = camera->u0(), model.v0 = camera->v0();
    model.width = static_cast<unsigned>(first.cols), model.height = static_cast<unsigned>(first.rows);
  } else {
    throw UsageError("--dof 6 with --images: needs --camera (the pixel size turns the image into metres)");
  }
  return model;
}

// --dof 6: the planar tracker, from the sample's pose in the first frame (the file's, else the
// simulator's) and the metric camera.
void Tracking::setUpPlanar() {
  const semvs::CameraModel model = planarCamera();
  cMo0 = s.file_pose ? *s.file_pose : true_cMo0;
  semvs::PlanarPoseTrackerOptions po;
  po.rigid = tracker_options;
  // The stage ramps each frame's velocity step at its acceleration limit (MovingSampleMicroscope).
  if (s.stage) po.max_acceleration = s.stage->limits().max_linear_acceleration;
  planar = std::make_unique<semvs::PlanarPoseTracker>(model, po);
  planar->initialize(first, frame.scan_start, frame.timestamp, s.rect, cMo0);
}

void Tracking::addTemplateRow() {
  Row row;
  row.r.status = semvs::TrackStatus::kTracked;
  row.r.confidence = 1;
  finishRow(row, frame, first);
  row.six_done = s.o.six, row.six = relativePose(cMo0, cMo0), row.six_std = {0, 0, 0, 0, 0};
  rows.push_back(row);
}

void Tracking::finishRow(Row& row, const semvs::Frame& f, const cv::Mat& image) {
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
  }
  if (s.sim.sem) {
    row.truth_z = s.sim.sem->sampleFocusDistance(row.t);
    const double sigma = beam->sigmaPixels(s.sim.sem->focusError(row.t));
    const double d = sigma * sigma - sigma_template * sigma_template;
    row.truth_sigma = std::copysign(std::sqrt(std::abs(d)), d);
    row.truth_six = relativePose(s.sim.sem->imagedSamplePose(row.t), true_cMo0);
  }
  if (s.filter) {
    row.wd = s.microscope ? f.working_distance : s.w0;
    const semvs::DepthEstimate e = s.filter->update(templateSharpness(image, s.rect, row.r.warp), row.wd,
                                                    row.frame == 0 ? 0.0 : row.t - t_prev);
    row.z = e.depth, row.z_std = e.depth_std;
    if (planar) planar->setDepth(row.z, row.z_std);
  }
  t_prev = row.t;
}

// Re-acquisition of a lost frame: where the whole frame registers against the first, then the tracker
// from there. If that fails too, the tracker goes on from its last good warp.
bool Tracking::reacquire(const cv::Mat& image, semvs::TrackResult* result) {
  try {
    const semvs::CoarseRegistration reg = semvs::registerCoarse(image, first, centre.x(), centre.y());
    tracker->reset(warpFromCoarse(reg, centre, c0));
    const semvs::TrackResult again = tracker->track(image);
    if (again.ok()) {
      *result = again;
      return true;
    }
  } catch (const Error&) {  // a frame the registration cannot use (blank): still lost
  }
  tracker->reset(last_warp, last_sigma);
  return false;
}

// One frame through the tracker of the mode: the template tracker (with re-acquisition), or the planar
// tracker, whose final results come smoother_lag frames later.
void Tracking::trackFrame(Row& row, const cv::Mat& image, const semvs::Frame& f) {
  const auto t0 = std::chrono::steady_clock::now();
  const double c0_ms = processCpuMs();
  if (planar) {
    planar_rows.push_back(row.frame);
    const semvs::PlanarPoseResult p = planar->track(image, f.scan_start, f.timestamp);
    // The rigid warp's columns, the 6-DoF fit's status: the template tracker calls frames of sparse or
    // photographed samples lost that the fit explains down to the noise.
    row.r = p.rigid;
    row.r.status = p.status;
    for (semvs::PlanarPoseResult fin; planar->popFinal(&fin);) storeFinal(rows, planar_rows, fin, cMo0);
  } else {
    row.r = tracker->track(image);
    if (!row.r.ok()) row.reacquired = reacquire(image, &row.r);
  }
  row.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  row.cpu_ms = processCpuMs() - c0_ms;
}

// Frame k into `frame`, with the focus wobble of --depth; false, with the stop and its fault, if the
// microscope or the sequence fails.
bool Tracking::scanNext(int k) {
  if (s.microscope && s.o.depth) {
    if (const semvs::Status st = s.microscope->setWorkingDistance(s.w0 + (k % 2 ? -s.wobble : s.wobble));
        !st) {
      stop = semvs::AutofocusStop::kSetFailed, fault = st;
      return false;
    }
  }
  if (const semvs::Status st = s.acquire(&frame); !st) {
    fault = st;
    stop = st.code() == semvs::StatusCode::kStopped   ? semvs::AutofocusStop::kStopped
           : s.moving && !s.moving->stageStatus()     ? semvs::AutofocusStop::kStageFault
           : st.code() == semvs::StatusCode::kTimeout ? semvs::AutofocusStop::kFrameTimeout
                                                      : semvs::AutofocusStop::kAcquireFailed;
    return false;
  }
  return true;
}

void Tracking::addRow(int k, const cv::Mat& image) {
  Row row;
  row.frame = k;
  // A blank or saturated frame is no measurement: the tracker would read it as an extreme blur.
  if (semvs::frameLost(image, semvs::FrameCheckOptions{}, &row.blank)) {
    row.r.warp = last_warp, row.r.sigma_px = last_sigma;
    row.r.status = semvs::TrackStatus::kLost;
  } else {
    rows.push_back(row);  // the planar tracker's final results may arrive for this row already
    trackFrame(rows.back(), image, frame);
    row = rows.back();
    rows.pop_back();
  }
  reacquisitions += row.reacquired;
  row.lost = row.lost || !row.r.ok();
  if (!row.lost) last_warp = row.r.warp, last_sigma = row.r.sigma_px;
  finishRow(row, frame, image);
  rows.push_back(row);
}

void Tracking::trackFrames() {
  for (int k = 1; k <= s.total; ++k) {
    if (!scanNext(k)) break;
    const cv::Mat image = semvs::asMat(frame.image);
    if (image.size() != first.size())
      throw Error((s.sequence.empty() ? "frame " + std::to_string(k) : s.sequence[k]) + " is " +
                  std::to_string(image.cols) + "x" + std::to_string(image.rows) + ", the first was " +
                  std::to_string(first.cols) + "x" + std::to_string(first.rows));
    addRow(k, image);
    semvs::cli::progress(kProgram, k, s.total, "frame");
  }
}

// The planar tracker's last final results, the stage stopped and the working distance set back, before an
// interrupted run ends without outputs.
void Tracking::finish() {
  if (planar) {
    planar->finish();
    for (semvs::PlanarPoseResult fin; planar->popFinal(&fin);) storeFinal(rows, planar_rows, fin, cMo0);
  }
  if (s.stage && s.moving) s.stage->stop();
  if (s.microscope && s.o.depth) s.microscope->setWorkingDistance(s.w0);
  semvs::cli::checkInterrupted(std::string("tracking: ") + semvs::toString(stop) + " after " +
                               std::to_string(rows.size() - 1) + " frames" +
                               (s.stage ? "; stage stopped" : ""));
}

// The counts over the frames after the first.
struct Counts {
  std::vector<int> lost;
  double ms_sum = 0, cpu_sum = 0;
  double mean_over = 1;  // the frames the means are over: at least 1
};

Counts countFrames(const std::vector<Row>& rows) {
  Counts c;
  for (const Row& w : rows) {
    if (w.frame > 0 && w.lost) c.lost.push_back(w.frame);
    if (w.frame > 0) c.ms_sum += w.ms, c.cpu_sum += w.cpu_ms;
  }
  c.mean_over = std::max<double>(1, static_cast<double>(rows.size()) - 1);
  return c;
}

// The --json summary (docs/tracking.md).
nlohmann::json summaryJson(const Session& s, const Tracking& t, const Counts& c) {
  const Options& o = s.o;
  const int frames = static_cast<int>(t.rows.size()) - 1;
  nlohmann::json out;
  out["source"] = s.microscope ? (s.sim.sem ? "scene" : "devices") : "images";
  if (s.scene) out["scene"] = o.scene_file;
  if (!o.images.empty()) out["images"] = o.images;
  out["motion"] = o.motion.toString();
  out["dof"] = o.six ? 6 : 4;
  out["template"] = {s.rect.x, s.rect.y, s.rect.width, s.rect.height};
  out["frames"] = frames;
  out["frames_tracked"] = frames - static_cast<int>(c.lost.size());
  out["lost_frames"] = c.lost;
  out["reacquisitions"] = t.reacquisitions;
  out["mean_ms_per_frame"] = c.ms_sum / c.mean_over;
  out["mean_cpu_ms_per_frame"] = c.cpu_sum / c.mean_over;
  out["stop_reason"] = semvs::toString(t.stop);
  if (!t.fault.isOk()) out["status"] = t.fault.toString();
  if (o.depth) {
    out["focus_curve"] = s.fit.summary();
    out["depth_of_field_m"] = s.dof;
    out["wobble_m"] = s.wobble;
  }
  if (s.columns.truth) addTruthErrors(out, t.rows, s.columns);
  return out;
}

// All the outputs or none (an interrupt before the commit leaves none).
void writeOutputs(Session& s, const std::vector<Row>& rows, const nlohmann::json& summary) {
  const Options& o = s.o;
  if (!o.csv_out.empty()) writeCsv(s.outputs, o.csv_out, rows, s.columns);
  if (!o.json_out.empty()) s.outputs.stage(o.json_out, summary.dump(2) + "\n");
  writePlots(s.outputs, o.plot_out, o.plots_dir, rows, s.columns);
  semvs::cli::checkInterrupted("while writing the outputs");
  s.outputs.commit();
}

void printSummary(const Tracking& t, const Counts& c, const nlohmann::json& out) {
  std::printf("%s: %d frames, %d lost, %d re-acquired, %.1f ms per frame (%.1f ms of CPU), %s\n", kProgram,
              static_cast<int>(t.rows.size()) - 1, static_cast<int>(c.lost.size()), t.reacquisitions,
              c.ms_sum / c.mean_over, c.cpu_sum / c.mean_over, semvs::toString(t.stop));
  if (out.contains("rms_translation_px"))
    std::printf(
        "  against the simulator: translation rms %.3g px (max %.3g), rotation rms %.3g deg, x rms %.3g m, "
        "y rms %.3g m\n",
        out.at("rms_translation_px").get<double>(), out.at("max_translation_px").get<double>(),
        out.at("rms_rotation_deg").get<double>(), out.at("rms_X_m").get<double>(),
        out.at("rms_Y_m").get<double>());
  if (out.contains("six_dof")) {
    const nlohmann::json& six = out.at("six_dof");
    std::printf("  6-DoF: x %.3g m, y %.3g m, rx %.3g deg, ry %.3g deg, rz %.3g deg rms\n",
                six.at("rms_x_m").get<double>(), six.at("rms_y_m").get<double>(),
                six.at("rms_rx_deg").get<double>(), six.at("rms_ry_deg").get<double>(),
                six.at("rms_rz_deg").get<double>());
  }
}

// The run inside semvs::cli::run(): its errors, and an interrupt, end it before the outputs are committed.
int trackRun(const Options& o) {
  Session s(o);
  s.declareInputs();
  s.declareOutputs();
  s.loadInputFiles();
  s.openFrameSource();
  s.prepareDepth();
  Tracking t(s);
  t.start();
  t.trackFrames();
  t.finish();
  const Counts counts = countFrames(t.rows);
  const nlohmann::json summary = summaryJson(s, t, counts);
  writeOutputs(s, t.rows, summary);
  printSummary(t, counts, summary);
  return t.fault.isOk() ? semvs::cli::kExitOk : semvs::cli::kExitFailure;
}

}  // namespace

int main(int argc, char** argv) {
  Options options;
  if (const int parsed = parseCommandLine(argc, argv, &options); parsed >= 0) return parsed;
  if (const std::optional<std::string> why = usageError(&options)) {
    semvs::cli::printError(kProgram, *why);
    return semvs::cli::kExitUsage;
  }
  return semvs::cli::run(kProgram, [&options] { return trackRun(options); });
}
