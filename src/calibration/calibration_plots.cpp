#include "semvs/calibration/calibration_plots.hpp"

#include "semvs/io/output_set.hpp"
#include "semvs/io/plot.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

namespace semvs {

double residualMagnification(const CalibrationResult& r, double target_px) {
  double worst = 0;
  for (const auto& v : r.views)
    for (const auto& e : v.residuals) worst = std::max(worst, e.norm());
  if (!(worst > 0)) return 1.0;
  const double raw = target_px / worst;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {5.0, 2.0, 1.0})
    if (m * p <= raw) return m * p;
  return p;
}

cv::Mat renderResidualImage(const cv::Mat& image, const ViewResult& view, double magnify) {
  cv::Mat g = image;
  if (g.depth() != CV_8U) cv::normalize(image, g, 0, 255, cv::NORM_MINMAX, CV_8U);
  cv::Mat out;
  if (g.channels() == 1)
    cv::cvtColor(g, out, cv::COLOR_GRAY2BGR);
  else
    out = g.clone();
  const int shift = 4;  // sub-pixel drawing
  const double f = 1 << shift;
  for (size_t i = 0; i < view.points.size(); ++i) {
    const Eigen::Vector2d p = view.points[i];
    const cv::Point a(cvRound(p.x() * f), cvRound(p.y() * f));
    cv::circle(out, a, 3 << shift, cv::Scalar(0, 200, 0), 1, cv::LINE_AA, shift);
    if (i < view.residuals.size()) {
      const Eigen::Vector2d q = p + magnify * view.residuals[i];
      cv::line(out, a, cv::Point(cvRound(q.x() * f), cvRound(q.y() * f)), cv::Scalar(0, 0, 255), 1,
               cv::LINE_AA, shift);
    }
  }
  char caption[256];
  std::snprintf(caption, sizeof caption, "rms %.3f px, residuals x%g", view.rms_px, magnify);
  cv::putText(out, caption, cv::Point(10, 24), cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(0, 0, 0), 3,
              cv::LINE_AA);
  cv::putText(out, caption, cv::Point(10, 24), cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(0, 255, 255), 1,
              cv::LINE_AA);
  return out;
}

namespace {

std::string viewPlotFile(const std::string& dir, size_t view) {
  char name[64];
  std::snprintf(name, sizeof name, "view_%02zu_residuals.png", view);
  return (std::filesystem::path(dir) / name).string();
}

std::string summaryPlotFile(const std::string& dir) {
  return (std::filesystem::path(dir) / "residuals_per_view.png").string();
}

}  // namespace

std::vector<std::string> calibrationPlotFiles(const std::string& dir, size_t views) {
  std::vector<std::string> files;
  for (size_t i = 0; i < views; ++i) files.push_back(viewPlotFile(dir, i));
  files.push_back(summaryPlotFile(dir));
  return files;
}

std::vector<std::string> saveCalibrationPlots(const CalibrationResult& r, const std::string& dir) {
  OutputSet outputs;
  outputs.addOutputDirectory(dir, "");
  for (const std::string& f : calibrationPlotFiles(dir, r.views.size())) outputs.addOutput(f, "");
  saveCalibrationPlots(r, dir, outputs);
  return outputs.commit();
}

std::vector<std::string> saveCalibrationPlots(const CalibrationResult& r, const std::string& dir,
                                              OutputSet& outputs) {
  std::vector<std::string> written;
  const double magnify = residualMagnification(r);
  PlotSeries rms;
  rms.label = "rms residual per view";
  rms.markers = true;
  for (size_t i = 0; i < r.views.size(); ++i) {
    const ViewResult& v = r.views[i];
    if (!v.used) continue;
    rms.x.push_back(static_cast<double>(i));
    rms.y.push_back(v.rms_px);
    const cv::Mat image = cv::imread(v.name, cv::IMREAD_UNCHANGED);
    if (image.empty()) continue;  // views given as point sets have no image
    const std::string path = viewPlotFile(dir, i);
    outputs.stageImage(path, renderResidualImage(image, v, magnify));
    written.push_back(path);
  }
  PlotOptions po;
  po.title = std::string("calibration residuals (") + toString(r.model) + ", distortion " +
             toString(r.distortion_model) + ")";
  po.x_label = "view";
  po.y_label = "rms residual (px)";
  po.h_lines = {r.rms_px};
  const std::string path = summaryPlotFile(dir);
  savePlot(outputs, path, {rms}, po);
  written.push_back(path);
  return written;
}

}  // namespace semvs
