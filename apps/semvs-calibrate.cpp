// semvs-calibrate: calibrates an SEM (or any camera) from images of a planar pattern with the parallel or the
// perspective model, or picks the model (auto). docs/calibration.md describes the method and the files.
//   semvs-calibrate --pattern P.yaml --model parallel|perspective|auto [--distortion none|radial|full]
//                   [--magnification M] --output calib.yaml [--report report.json] [--plots DIR]
//                   [--approximate-poses poses.json] [--robust-loss none|huber|cauchy] [--max-rms PX]
//                   [--reject-outliers] IMAGES...
// Progress goes to stderr, a short summary to stdout. The outputs are checked before the run (none may be an
// input or an existing non-regular file: exit 2) and written together at its end (docs/outputs.md); on a
// failure nothing is written, the previous outputs stay as they were, and the exit code is 1 with a one-line
// reason.
#include "cli.hpp"
#include "interrupt.hpp"

#include "semvs/calibration/calibration_io.hpp"
#include "semvs/calibration/calibration_plots.hpp"
#include "semvs/calibration/calibrator.hpp"
#include "semvs/calibration/model_selection.hpp"
#include "semvs/calibration/pattern_detection.hpp"
#include "semvs/calibration/view_outliers.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "semvs/io/input_file.hpp"
#include "semvs/io/output_set.hpp"
#include "semvs/io/pattern_spec.hpp"

#include <glog/logging.h>
#include <nlohmann/json.hpp>
#include <opencv2/core/utils/logger.hpp>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>
#include <optional>
#include <thread>

namespace fs = std::filesystem;
using semvs::Error;

namespace {

const char* kProgram = "semvs-calibrate";
const std::string kUnreadable = "unreadable: ";  // prefix of a detection's reason when the file was no image

// The ViSP file of the perspective model sits beside calib.yaml; it must never be the output file itself.
std::string vispXmlPath(const std::string& output) {
  const std::string xml = fs::path(output).replace_extension(".xml").string();
  return xml == output ? fs::path(output).replace_extension(".visp.xml").string() : xml;
}

std::string withStd(const semvs::ParameterEstimate& p) {
  char buf[128];
  if (std::isfinite(p.std))
    std::snprintf(buf, sizeof buf, "%s = %.8g +- %.2g", p.name.c_str(), p.value, p.std);
  else
    std::snprintf(buf, sizeof buf, "%s = %.8g (std undetermined)", p.name.c_str(), p.value);
  return buf;
}

}  // namespace

int main(int argc, char** argv) {
  // Ceres' solver warnings and OpenCV's decoder warnings are not progress; the tool reports failures itself.
  FLAGS_minloglevel = 2;
  cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_ERROR);
  CLI::App app{"Calibrates an SEM from images of a planar pattern (docs/calibration.md).", kProgram};
  std::string approx_file;
  std::string pattern_file, model_text = "auto", distortion_text = "none", output, report, plots,
                            loss_text = "none";
  double magnification = 0, loss_scale = 1.0, max_rms = 1.0;
  bool reject_outliers = false;
  std::vector<std::string> images;
  app.add_option("--pattern", pattern_file, "pattern file {type: chessboard|circles, cols, rows, spacing}")
      ->required()
      ->check(semvs::cli::inputFile("pattern"));
  app.add_option("--model", model_text, "parallel, perspective or auto (fit both, choose)")
      ->check(CLI::IsMember({"parallel", "perspective", "auto"}))
      ->required();
  app.add_option("--distortion", distortion_text, "none, radial or full (radial k, skew, spiral s1, s2)")
      ->check(CLI::IsMember({"none", "radial", "full"}));
  app.add_option("--magnification", magnification, "SEM magnification, to report px/M and py/M (1e-3 to 1e7)")
      ->check(semvs::cli::finiteIn(1e-3, 1e7));
  app.add_option("--robust-loss", loss_text, "none, huber or cauchy")
      ->check(CLI::IsMember({"none", "huber", "cauchy"}));
  app.add_option("--robust-scale", loss_scale, "residual (px) where the robust loss bends (1e-6 to 1e6)")
      ->check(semvs::cli::finiteIn(1e-6, 1e6));
  app.add_option("--max-rms", max_rms,
                 "a solution whose rms residual (px) is above this is not written: exit 1 (1e-6 to 1e6)")
      ->check(semvs::cli::finiteIn(1e-6, 1e6));
  app.add_flag("--reject-outliers", reject_outliers,
               "drop the views whose rms is above 3 x the median of the views' rms, and solve again");
  app.add_option("--output", output,
                 "calibration file (YAML); with the perspective model also a ViSP XML beside it")
      ->required()
      ->check(semvs::cli::nonEmptyPath());
  app.add_option("--report", report, "JSON report")->check(semvs::cli::nonEmptyPath());
  app.add_option(
         "--approximate-poses", approx_file,
         "JSON array, one [x, y, z, rx_deg, ry_deg, rz_deg] pose cMo per image (the report's 'pose'), "
         "to pick each view's tilt sign (parallel model)")
      ->check(semvs::cli::inputFile("approximate poses"));
  app.add_option("--plots", plots, "directory for residual images and the summary plot")
      ->check(semvs::cli::nonEmptyPath());
  app.add_option("images", images,
                 "pattern images (regular files, at most " + std::to_string(semvs::kMaxInputImagePixels) +
                     " pixels each)")
      ->required()
      ->check(semvs::cli::inputFile("image"));
  app.footer(
      "Outputs (docs/outputs.md): checked before the run (each a regular file or new, none an input, exit 2 "
      "otherwise) and written together at its end, all or none.");
  const int parsed = semvs::cli::parse(app, argc, argv);
  if (parsed >= 0) return parsed;

  return semvs::cli::run(kProgram, [&]() -> int {
    // Checked before any work, written together at the end (docs/outputs.md).
    semvs::OutputSet outputs;
    outputs.addInput(pattern_file, "--pattern");
    if (app.count("--approximate-poses")) outputs.addInput(approx_file, "--approximate-poses");
    for (const std::string& image : images) outputs.addInput(image, "image");
    outputs.addOutput(output, "--output");
    if (model_text != "parallel") outputs.addOutput(vispXmlPath(output), "--output's ViSP XML");
    if (app.count("--report")) outputs.addOutput(report, "--report");
    if (app.count("--plots")) {
      outputs.addOutputDirectory(plots, "--plots");
      for (const std::string& f : semvs::calibrationPlotFiles(plots, images.size()))
        outputs.addOutput(f, "--plots");
    }
    outputs.check();
    const semvs::PatternSpec spec = semvs::loadPatternSpec(pattern_file);
    const bool auto_model = model_text == "auto";
    semvs::CalibrationOptions options;
    options.model = auto_model ? semvs::CameraModelKind::kParallel : semvs::parseCameraModelKind(model_text);
    options.distortion = semvs::parseDistortionModel(distortion_text);
    options.robust_loss = semvs::parseRobustLoss(loss_text);
    options.robust_loss_scale_px = loss_scale;
    options.progress = [](const std::string& line) { std::cerr << kProgram << ": " << line << "\n"; };

    // ---- detection ----
    semvs::CalibrationProblem problem;
    for (const auto& p : semvs::patternPoints(spec)) problem.object_points.emplace_back(p.x, p.y, p.z);
    const std::string kind =
        spec.type == semvs::PatternSpec::Type::kChessboard ? "chessboard" : "circle grid";
    // Detection dominates the run time (about 0.15 s of CPU per 1024x768 image): one worker per core.
    std::vector<semvs::PatternDetection> detections(images.size());
    {
      std::atomic<size_t> next{0};
      // readInputImage redirects stderr while it decodes: a line printed then would be lost.
      std::mutex& print = semvs::stderrLock();
      const unsigned workers =
          std::max(1u, std::min<unsigned>(std::thread::hardware_concurrency(), images.size()));
      auto work = [&]() {
        // After Ctrl-C no new image is started (interrupt.hpp).
        for (size_t i = next++; i < images.size() && !semvs::cli::interrupted(); i = next++) {
          try {
            detections[i] = semvs::detectPatternInFile(images[i], spec);
          } catch (const semvs::Error& e) {  // the file is not a readable image: fatal after the join
            detections[i].reason = kUnreadable + std::string(e.what());
          } catch (const std::exception& e) {  // a worker must not throw: keep it as the view's reason
            detections[i].reason = "detection failed (" + semvs::echoed(e.what(), 160) + ")";
          }
          const std::string line =
              "image " + std::to_string(i + 1) + " of " + std::to_string(images.size()) + " (" + images[i] +
              "): " +
              (detections[i].found ? std::to_string(detections[i].points.size()) + " points"
                                   : detections[i].reason);
          std::lock_guard<std::mutex> lock(print);
          std::cerr << kProgram << ": " << semvs::echoed(line, line.size()) << "\n";  // one line
        }
      };
      std::vector<std::thread> pool;
      for (unsigned w = 1; w < workers; ++w) pool.emplace_back(work);
      work();
      for (auto& t : pool) t.join();
    }
    semvs::cli::checkInterrupted("while detecting the pattern");
    for (size_t i = 0; i < images.size(); ++i) {
      const semvs::PatternDetection& d = detections[i];
      // A file that cannot be read is a mistake on the command line, not a view without the pattern.
      if (d.reason.rfind(kUnreadable, 0) == 0) throw Error(d.reason.substr(kUnreadable.size()));
      semvs::CalibrationView view;
      view.name = images[i];
      view.used = d.found;
      view.reason = d.reason;
      if (d.found) {
        if (problem.width == 0) {
          problem.width = d.width;
          problem.height = d.height;
        } else if (d.width != problem.width || d.height != problem.height) {
          view.used = false;
          view.reason = "image size " + std::to_string(d.width) + "x" + std::to_string(d.height) +
                        " differs from " + std::to_string(problem.width) + "x" +
                        std::to_string(problem.height);
        }
        view.points = d.points;
      }
      if (!view.used) std::cerr << kProgram << ": " << images[i] << " not used: " << view.reason << "\n";
      problem.views.push_back(view);
    }
    if (problem.usedViewCount() == 0) {
      // A grid found but refused by the sanity checks says more than "not found": name the first.
      std::string rejected;
      for (const semvs::PatternDetection& d : detections)
        if (d.reason.rfind("grid rejected", 0) == 0) {
          rejected = "; " + d.reason;
          break;
        }
      throw Error("pattern not found in any of the " + std::to_string(images.size()) +
                  " images (expected a " + std::to_string(spec.cols) + "x" + std::to_string(spec.rows) + " " +
                  kind + "; check cols and rows in " + pattern_file + ")" + rejected);
    }

    if (!approx_file.empty()) {
      const std::string text =
          semvs::readInputFile(approx_file, semvs::kMaxTextFileBytes, "approximate poses");
      nlohmann::json j;
      try {
        j = nlohmann::json::parse(text);
      } catch (const std::exception&) {
        throw Error("--approximate-poses '" + approx_file + "': not valid JSON");
      }
      if (!j.is_array() || j.size() != images.size())
        throw Error("--approximate-poses '" + approx_file + "': expected an array of " +
                    std::to_string(images.size()) + " poses, one per image");
      for (const auto& p : j) {
        if (!p.is_array() || p.size() != 6)
          throw Error("--approximate-poses '" + approx_file +
                      "': each pose is [x, y, z, rx_deg, ry_deg, rz_deg]");
        std::array<double, 6> a;
        for (int k = 0; k < 6; ++k) {
          if (!p[k].is_number() || !std::isfinite(p[k].get<double>()))
            throw Error("--approximate-poses '" + approx_file + "': non-finite or non-numeric pose entry");
          a[k] = p[k].get<double>();
        }
        options.approximate_poses.push_back(semvs::toHomogeneous(semvs::StagePose::fromArray(a)));
      }
    }

    // ---- calibration ----
    std::optional<semvs::ModelComparison> comparison;
    semvs::CalibrationResult result;
    auto solve = [&]() {
      if (auto_model) {
        comparison = semvs::compareModels(problem, options);
        result = comparison->chosenResult();
        std::cerr << kProgram << ": model selection: " << comparison->reason << "\n";
      } else {
        result = semvs::calibrate(problem, options);
      }
      // Degenerate views or a failed solver: the run failed (exit 1), nothing written.
      if (!result.ok()) throw Error(result.brief());
    };
    solve();
    semvs::ViewOutliers outliers = semvs::findOutlierViews(result);
    std::vector<std::string> dropped;  // names of the views --reject-outliers left out
    std::vector<std::string> dropped_reasons(problem.views.size());
    if (reject_outliers && !outliers.views.empty()) {
      for (size_t i : outliers.views) {
        dropped_reasons[i] = semvs::outlierReason(result, outliers, i) + " (dropped by --reject-outliers)";
        problem.views[i].used = false;
        problem.views[i].reason = dropped_reasons[i];
        dropped.push_back(problem.views[i].name);
        std::cerr << kProgram << ": " << problem.views[i].name << " dropped: " << dropped_reasons[i] << "\n";
      }
      solve();
      outliers = semvs::findOutlierViews(result);
    }
    for (size_t i : outliers.views)
      std::cerr << kProgram << ": " << result.views[i].name << " "
                << semvs::outlierReason(result, outliers, i) << "\n";
    if (!(result.rms_px <= max_rms)) {
      char line[160];
      std::snprintf(line, sizeof line, "rms %.4g px of the %s solution is above --max-rms %g px",
                    result.rms_px, semvs::toString(result.model), max_rms);
      std::string why = line;
      if (auto_model) why += " (the model --model auto chose)";
      why += "; nothing written";
      if (!outliers.views.empty())
        why += " (" + std::to_string(outliers.views.size()) + " outlier view(s), first " +
               result.views[outliers.views.front()].name + ": --reject-outliers drops them)";
      throw Error(why);
    }

    semvs::cli::checkInterrupted("while calibrating");
    // ---- outputs: every file is staged first, then all are published together ----
    const bool perspective = result.model == semvs::CameraModelKind::kPerspective;
    semvs::CalibrationFile file = semvs::CalibrationFile::from(result, magnification);
    const std::string xml = perspective ? vispXmlPath(output) : "";
    if (perspective) file.visp_xml = fs::path(xml).filename().string();
    std::vector<std::string> plot_files;
    if (!plots.empty()) plot_files = semvs::saveCalibrationPlots(result, plots, outputs);
    if (!report.empty()) {
      nlohmann::json j = nlohmann::json::parse(
          semvs::calibrationReportJson(result, comparison ? &*comparison : nullptr, magnification));
      for (size_t i = 0; i < dropped_reasons.size(); ++i)
        if (!dropped_reasons[i].empty()) j["views"][i]["outlier"] = true;
      j["outlier_rejection"] = {
          {"enabled", reject_outliers}, {"factor", outliers.factor}, {"dropped", dropped}};
      outputs.stage(report, j.dump(2) + "\n");
    }
    if (perspective)
      outputs.stageWith(xml, [&](const std::string& tmp) { semvs::saveVispCameraXml(result, tmp); });
    outputs.stageWith(output, [&](const std::string& tmp) { semvs::saveCalibrationYaml(file, tmp); });
    semvs::cli::checkInterrupted("while writing the outputs");
    outputs.commit();

    // ---- summary ----
    std::cout << "model: " << semvs::toString(result.model)
              << (auto_model ? " (auto: " + comparison->reason + ")" : "") << "\n";
    std::cout << "views used: " << problem.usedViewCount() << " of " << problem.views.size()
              << (dropped.empty() ? "" : " (" + std::to_string(dropped.size()) + " outliers dropped)")
              << "\n";
    for (const auto& p : result.intrinsics) std::cout << "  " << withStd(p) << "\n";
    if (!perspective)
      std::cout << "  u0, v0 fixed at the image centre (" << result.u0 << ", " << result.v0 << ")\n";
    for (const auto& p : result.distortion_terms)
      std::cout << "  " << withStd(p) << (p.significant ? " (significant)" : " (not significant)") << "\n";
    if (magnification > 0)
      std::cout << "  px/M = " << result.px / magnification << ", py/M = " << result.py / magnification
                << (perspective ? " pixels" : " pixels per metre") << "\n";
    std::printf("rms residual: %.4f px (%d iterations, %s)\n", result.rms_px, result.summary.iterations,
                result.summary.converged ? "converged" : result.summary.termination.c_str());
    std::cout << "wrote " << output << (perspective ? ", " + xml : "")
              << (report.empty() ? "" : ", " + report);
    if (!plots.empty()) std::cout << ", " << plot_files.size() << " plots in " << plots;
    std::cout << "\n";
    return semvs::cli::kExitOk;
  });
}
