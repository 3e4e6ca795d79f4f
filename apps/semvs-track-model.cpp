// semvs-track-model: tracks a CAD part (.cao) in one or several SEM views, frame by frame, from image
// sequences or from a simulation with ground truth (docs/model-tracking.md).
#include "cli.hpp"
#include "interrupt.hpp"

#include "semvs/calibration/camera_file.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sim/scan_noise.hpp"
#include "semvs/io/input_file.hpp"
#include "semvs/io/output_set.hpp"
#include "semvs/io/plot.hpp"
#include "semvs/io/usage_error.hpp"
#include "semvs/tracking/cao_model.hpp"
#include "semvs/tracking/model_render.hpp"
#include "semvs/tracking/model_tracker.hpp"
#include "semvs/tracking/views_file.hpp"

#include <nlohmann/json.hpp>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <sstream>

using semvs::Error;

namespace {

const char* kProgram = "semvs-track-model";
constexpr int kMaxFrames = 100000;

// An image sequence 'NAME=PREFIX%0Nd SUFFIX': exactly one %d or %0Nd conversion, no other '%'. Formatted by
// hand: the pattern is the user's, never a printf format.
struct Sequence {
  std::string view, prefix, suffix;
  int width = 0;  // zero padding, 0: none

  std::string file(int i) const {
    std::string n = std::to_string(i);
    if (static_cast<int>(n.size()) < width) n.insert(0, width - n.size(), '0');
    return prefix + n + suffix;
  }
};

Sequence parseSequence(const std::string& text) {
  const std::string expected =
      "expected NAME=PATTERN with one %d or %0Nd (N <= 9) for the frame number, got '" + text + "'";
  const auto eq = text.find('=');
  if (eq == std::string::npos || eq == 0 || eq + 1 == text.size())
    throw CLI::ValidationError("--images", expected);
  Sequence s;
  s.view = text.substr(0, eq);
  const std::string pattern = text.substr(eq + 1);
  const auto pct = pattern.find('%');
  if (pct == std::string::npos || pattern.find('%', pct + 1) != std::string::npos)
    throw CLI::ValidationError("--images", expected);
  std::size_t k = pct + 1;
  if (k < pattern.size() && pattern[k] == '0') {
    ++k;
    if (k < pattern.size() && pattern[k] >= '1' && pattern[k] <= '9')
      s.width = pattern[k++] - '0';
    else
      throw CLI::ValidationError("--images", expected);
  }
  if (k >= pattern.size() || pattern[k] != 'd') throw CLI::ValidationError("--images", expected);
  s.prefix = pattern.substr(0, pct);
  s.suffix = pattern.substr(k + 1);
  return s;
}

semvs::StagePose poseOf(const std::vector<double>& v) {
  return semvs::StagePose::fromArray({v[0], v[1], v[2], v[3], v[4], v[5]});
}

// The simulated run's ground truth: world_from_part moves linearly in (x, y, z, rx, ry, rz) from the initial
// pose by `motion` over the frames.
vpHomogeneousMatrix truePose(const std::vector<double>& initial, const std::vector<double>& motion, int i,
                             int n) {
  const double t = n > 1 ? static_cast<double>(i) / (n - 1) : 0.0;
  std::vector<double> p(6);
  for (int k = 0; k < 6; ++k) p[k] = initial[k] + t * motion[k];
  return semvs::toHomogeneous(poseOf(p));
}

// The simulated SEM images of the part in every view: SEM contrast and per-pixel defocus (focus on the
// part's initial origin in each view), then the simulated SEM's scan noise.
class SimulatedViews {
 public:
  SimulatedViews(const semvs::CaoModel& model, const semvs::ViewsFile& views,
                 const std::vector<semvs::TrackingCamera>& cams, const vpHomogeneousMatrix& wMo0,
                 int scan_speed, std::uint64_t seed)
      : model_(model), cams_(cams) {
    for (std::size_t v = 0; v < cams.size(); ++v) {
      semvs::SemRenderOptions o;
      o.width = static_cast<int>(views.views[v].camera.width);
      o.height = static_cast<int>(views.views[v].camera.height);
      o.focus_depth_m = (cams[v].cMw * wMo0)[2][3];
      options_.push_back(o);
      noise_.emplace_back(scan_speed, seed * 7919 + v);
    }
  }
  std::vector<cv::Mat> frame(const vpHomogeneousMatrix& wMo) {
    std::vector<cv::Mat> images;
    for (std::size_t v = 0; v < cams_.size(); ++v)
      images.push_back(noise_[v].apply(semvs::renderModelSem(model_, cams_[v], wMo, options_[v])));
    return images;
  }

 private:
  const semvs::CaoModel& model_;
  const std::vector<semvs::TrackingCamera>& cams_;
  std::vector<semvs::SemRenderOptions> options_;
  std::vector<semvs::SemScanNoise> noise_;
};

// The status as one CSV word.
const char* statusWord(semvs::ModelTrackStatus status) {
  switch (status) {
    case semvs::ModelTrackStatus::kOk:
      return "ok";
    case semvs::ModelTrackStatus::kTooFewPoints:
      return "too_few_points";
    case semvs::ModelTrackStatus::kNotConverged:
      return "not_converged";
    case semvs::ModelTrackStatus::kDegenerate:
      return "degenerate";
  }
  return "unknown";
}

struct Row {
  semvs::ModelTrackResult r;
  Eigen::Matrix<double, 6, 1> error = Eigen::Matrix<double, 6, 1>::Zero();  // against the truth (simulation)
};

std::string csvOf(const std::vector<Row>& rows, const std::vector<vpHomogeneousMatrix>& truth) {
  std::ostringstream csv;
  csv << "frame,status,x_m,y_m,z_m,rx_deg,ry_deg,rz_deg,std_tx_m,std_ty_m,std_tz_m,std_rx_deg,std_ry_deg,"
         "std_rz_deg,weakest_tx,weakest_ty,weakest_tz,weakest_rx,weakest_ry,weakest_rz,weakest_sigma,"
         "control_points,residual_rms_px";
  if (!truth.empty())
    csv << ",true_x_m,true_y_m,true_z_m,true_rx_deg,true_ry_deg,true_rz_deg,err_tx_m,err_ty_m,"
           "err_tz_m,err_rx_deg,err_ry_deg,err_rz_deg";
  csv << "\n";
  char buf[64];
  const auto num = [&](double x) {
    std::snprintf(buf, sizeof buf, ",%.9g", x);
    csv << buf;
  };
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const auto& r = rows[i].r;
    csv << i << "," << statusWord(r.status);
    for (double x : semvs::toStagePose(r.wMo).toArray()) num(x);
    for (int k = 0; k < 6; ++k)
      num(std::sqrt(std::max(0.0, r.covariance(k, k))) * (k < 3 ? 1 : semvs::rad2deg(1)));
    for (int k = 0; k < 6; ++k) num(r.resolvability.weakest_direction[k]);
    num(r.resolvability.weakest_sigma);
    csv << "," << r.matched;
    num(r.residual_rms_px);
    if (!truth.empty()) {
      for (double x : semvs::toStagePose(truth[i]).toArray()) num(x);
      for (int k = 0; k < 6; ++k) num(rows[i].error[k] * (k < 3 ? 1 : semvs::rad2deg(1)));
    }
    csv << "\n";
  }
  return csv.str();
}

nlohmann::json summaryOf(const std::vector<Row>& rows, bool simulated) {
  const char* dof[6] = {"tx_m", "ty_m", "tz_m", "rx_deg", "ry_deg", "rz_deg"};
  int ok = 0;
  double points = 0, rms = 0;
  Eigen::Matrix<double, 6, 1> predicted = Eigen::Matrix<double, 6, 1>::Zero(), sum = predicted,
                              sum2 = predicted;
  for (const auto& row : rows) {
    if (!row.r.ok()) continue;
    ++ok;
    points += row.r.matched;
    rms += row.r.residual_rms_px;
    predicted += row.r.covariance.diagonal().cwiseMax(0).cwiseSqrt();
    sum += row.error;
    sum2 += row.error.cwiseProduct(row.error);
  }
  nlohmann::json j = {
      {"frames", rows.size()}, {"tracked", ok}, {"failed", static_cast<int>(rows.size()) - ok}};
  if (ok == 0) return j;
  j["mean_control_points"] = points / ok;
  j["mean_residual_rms_px"] = rms / ok;
  nlohmann::json std_predicted, std_measured, bias, ratio;
  for (int k = 0; k < 6; ++k) {
    const double unit = k < 3 ? 1 : semvs::rad2deg(1);
    std_predicted[dof[k]] = predicted[k] / ok * unit;
    if (simulated && ok > 1) {
      const double mean = sum[k] / ok;
      const double sd = std::sqrt(std::max(0.0, sum2[k] / ok - mean * mean) * ok / (ok - 1.0));
      std_measured[dof[k]] = sd * unit;
      bias[dof[k]] = mean * unit;
      ratio[dof[k]] = sd / (predicted[k] / ok);
    }
  }
  j["mean_predicted_std"] = std_predicted;
  if (simulated && ok > 1) {
    j["measured_error_std"] = std_measured;
    j["mean_error"] = bias;
    j["measured_over_predicted"] = ratio;
  }
  return j;
}

cv::Mat plotOf(const std::vector<Row>& rows) {
  semvs::PlotSeries sx{"x", {}, {}}, sy{"y", {}, {}}, sz{"z", {}, {}}, rx{"rx", {}, {}}, ry{"ry", {}, {}},
      rz{"rz", {}, {}};
  const semvs::StagePose p0 = semvs::toStagePose(rows.front().r.wMo);
  for (std::size_t i = 0; i < rows.size(); ++i) {
    if (!rows[i].r.ok()) continue;
    const semvs::StagePose p = semvs::toStagePose(rows[i].r.wMo);
    const double f = static_cast<double>(i);
    for (auto* s : {&sx, &sy, &sz, &rx, &ry, &rz}) s->x.push_back(f);
    sx.y.push_back((p.x - p0.x) * 1e6), sy.y.push_back((p.y - p0.y) * 1e6),
        sz.y.push_back((p.z - p0.z) * 1e6);
    rx.y.push_back(p.rx_deg - p0.rx_deg), ry.y.push_back(p.ry_deg - p0.ry_deg),
        rz.y.push_back(p.rz_deg - p0.rz_deg);
  }
  semvs::PlotOptions po;
  po.height = 400;
  po.x_label = "frame";
  po.title = "Part position from the first frame (world frame)";
  po.y_label = "um";
  const cv::Mat top = semvs::renderPlot({sx, sy, sz}, po);
  po.title = "Part rotation from the first frame (x, y, z fixed angles)";
  po.y_label = "deg";
  const cv::Mat bottom = semvs::renderPlot({rx, ry, rz}, po);
  cv::Mat both;
  cv::vconcat(top, bottom, both);
  return both;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Tracks a CAD part (.cao) in one or several SEM views.", kProgram};
  std::string model_file, views_file, output, json_file, plot_file;
  std::vector<double> initial, motion{0, 0, 0, 0, 0, 0};
  std::vector<std::string> image_specs;
  int frames = 0, scan_speed = 3;
  std::uint64_t seed = 1;
  app.add_option("--model", model_file, "the part's CAD model (ViSP .cao, metres)")
      ->required()
      ->check(semvs::cli::inputFile("model"));
  app.add_option("--views", views_file, "the views file (YAML, docs/model-tracking.md)")
      ->required()
      ->check(semvs::cli::inputFile("views"));
  app.add_option("--initial-pose", initial, "world_from_part at the first frame: x,y,z,rx,ry,rz (m, deg)")
      ->required()
      ->delimiter(',')
      ->expected(6)
      ->check(semvs::cli::finiteIn(-1e3, 1e3));
  auto* images_opt =
      app.add_option("--images", image_specs,
                     "one image sequence per view: NAME=PATTERN, the frame number as %d or %04d "
                     "(from 0), e.g. cam0=run/a_%04d.png");
  auto* sim_opt = app.add_flag("--simulate",
                               "render the part in every view (SEM contrast, defocus and scan "
                               "noise) along a known trajectory instead of reading images");
  auto* motion_opt = app.add_option("--motion", motion,
                                    "with --simulate: the part's motion over the run, dx,dy,dz,drx,dry,drz "
                                    "(m, deg), linear in each coordinate")
                         ->delimiter(',')
                         ->expected(6)
                         ->check(semvs::cli::finiteIn(-360, 360));
  auto* speed_opt =
      app.add_option("--scan-speed", scan_speed, "with --simulate: the SEM scan speed, 1 to 8 (noise)")
          ->check(CLI::Range(1, 8));
  auto* seed_opt = app.add_option("--seed", seed, "with --simulate: the noise seed");
  app.add_option("--frames", frames,
                 "frames to track (default: --simulate 50; --images every frame found from 0 in every view)")
      ->check(CLI::Range(1, kMaxFrames));
  app.add_option("--output", output, "per-frame poses, std, weakest direction (CSV)")
      ->required()
      ->check(semvs::cli::nonEmptyPath());
  app.add_option("--json", json_file, "run summary (JSON)")->check(semvs::cli::nonEmptyPath());
  app.add_option("--plot", plot_file, "the pose against the frame number (PNG)")
      ->check(semvs::cli::nonEmptyPath());
  images_opt->excludes(sim_opt);
  motion_opt->needs(sim_opt);
  speed_opt->needs(sim_opt);
  seed_opt->needs(sim_opt);
  app.footer(
      "Outputs (docs/outputs.md): checked before tracking (each a regular file or new, none an input, exit 2 "
      "otherwise) and written together at the end, all or none. Progress on stderr.");
  const int parsed = semvs::cli::parse(app, argc, argv);
  if (parsed >= 0) return parsed;
  if (!*images_opt && !*sim_opt) {
    semvs::cli::printError(kProgram, "one of --images or --simulate is required");
    return semvs::cli::kExitUsage;
  }
  std::vector<Sequence> sequences;
  try {
    for (const auto& spec : image_specs) sequences.push_back(parseSequence(spec));
  } catch (const CLI::ValidationError& e) {
    semvs::cli::printError(kProgram, e.what());
    return semvs::cli::kExitUsage;
  }

  return semvs::cli::run(kProgram, [&]() -> int {
    const semvs::CaoModel model = semvs::loadCaoModel(model_file);
    const semvs::ViewsFile views =
        semvs::loadViewsFile(views_file, [](const std::string& path, unsigned width, unsigned height) {
          semvs::CameraFileOptions o;
          o.width = width;
          o.height = height;
          return semvs::loadCameraModel(path, o);
        });
    const std::vector<semvs::TrackingCamera> cams = views.trackingCameras();

    // One sequence per view, in the views file's order.
    std::vector<const Sequence*> by_view(views.views.size(), nullptr);
    for (const auto& s : sequences) {
      const auto it = std::find_if(views.views.begin(), views.views.end(),
                                   [&](const semvs::TrackingView& v) { return v.name == s.view; });
      if (it == views.views.end())
        throw semvs::UsageError("--images: no view named '" + s.view + "' in " + views_file);
      auto& slot = by_view[it - views.views.begin()];
      if (slot != nullptr) throw semvs::UsageError("--images: view '" + s.view + "' given twice");
      slot = &s;
    }
    if (!sequences.empty()) {
      for (std::size_t v = 0; v < by_view.size(); ++v) {
        if (by_view[v] == nullptr)
          throw semvs::UsageError("--images: expected a sequence for view '" + views.views[v].name + "'");
      }
      if (frames == 0) {
        const auto exists = [&](int i) {
          for (const auto* s : by_view) {
            if (!std::filesystem::is_regular_file(s->file(i))) return false;
          }
          return true;
        };
        while (frames < kMaxFrames && exists(frames)) ++frames;
        if (frames == 0)
          throw semvs::UsageError("--images: no frame 0 in every view (first: " + by_view[0]->file(0) + ")");
      }
    } else if (frames == 0) {
      frames = 50;
    }

    semvs::OutputSet outputs;
    outputs.addInput(model_file, "--model");
    outputs.addInput(views_file, "--views");
    for (const auto& v : views.views) {
      if (!v.camera_file.empty()) outputs.addInput(v.camera_file, "--views camera_file");
    }
    for (const auto* s : by_view) {
      if (s == nullptr) continue;
      for (int i = 0; i < frames; ++i) outputs.addInput(s->file(i), "--images " + s->view);
    }
    outputs.addOutput(output, "--output");
    if (!json_file.empty()) outputs.addOutput(json_file, "--json");
    if (!plot_file.empty()) outputs.addImageOutput(plot_file, "--plot");
    outputs.check();

    const semvs::ModelTracker tracker(model, cams);
    const vpHomogeneousMatrix wMo0 = semvs::toHomogeneous(poseOf(initial));
    std::unique_ptr<SimulatedViews> sim;
    if (*sim_opt) sim = std::make_unique<SimulatedViews>(model, views, cams, wMo0, scan_speed, seed);
    std::vector<Row> rows;
    std::vector<vpHomogeneousMatrix> truth;
    semvs::ModelTrackResult last;  // the last good cycle: its pose and its edges' contrast
    bool have_last = false;
    for (int i = 0; i < frames; ++i) {
      semvs::cli::checkInterrupted("at frame " + std::to_string(i + 1) + " of " + std::to_string(frames));
      std::vector<cv::Mat> images;
      if (sim) {
        truth.push_back(truePose(initial, motion, i, frames));
        images = sim->frame(truth.back());
      } else {
        for (std::size_t v = 0; v < by_view.size(); ++v) {
          const std::string file = by_view[v]->file(i);
          images.push_back(semvs::readInputImage(file, cv::IMREAD_GRAYSCALE, "--images " + by_view[v]->view));
          const auto& cam = views.views[v].camera;
          if (images.back().cols != static_cast<int>(cam.width) ||
              images.back().rows != static_cast<int>(cam.height))
            throw Error(file + ": expected a " + std::to_string(cam.width) + "x" +
                        std::to_string(cam.height) + " image (view '" + views.views[v].name + "'), got " +
                        std::to_string(images.back().cols) + "x" + std::to_string(images.back().rows));
        }
      }
      Row row;
      row.r = tracker.track(images, have_last ? last.wMo : wMo0, have_last ? &last : nullptr);
      if (sim) row.error = semvs::poseDifference(row.r.wMo, truth.back());
      // A lost frame leaves the next one to start from the last good pose.
      if (row.r.ok()) {
        last = row.r;
        have_last = true;
      }
      semvs::cli::progress(kProgram, i + 1, frames, row.r.summary());
      rows.push_back(std::move(row));
    }

    outputs.stage(output, csvOf(rows, truth));
    const nlohmann::json summary = summaryOf(rows, static_cast<bool>(sim));
    if (!json_file.empty()) outputs.stage(json_file, summary.dump(2) + "\n");
    if (!plot_file.empty()) outputs.stageImage(plot_file, plotOf(rows));
    semvs::cli::checkInterrupted("while writing the outputs");
    outputs.commit();
    std::cout << "tracked " << summary["tracked"] << " of " << frames << " frames; wrote " << output << "\n";
    return semvs::cli::kExitOk;
  });
}
