// Real images: the four grid36 images of ViSP's data set (circles 6x6, spacing 0.03 m, 640x480).
// The perspective model without distortion must give px, py, u0, v0 within 1 % of OpenCV's calibrateCamera on
// the same detections, and an rms no worse than OpenCV's by more than 0.01 px.
#include "semvs/calibration/calibrator.hpp"
#include "semvs/calibration/pattern_detection.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

namespace semvs {
namespace {

const char* kDir = "/usr/share/visp-images-data/ViSP-images/calibration/";

TEST(Grid36, PerspectiveMatchesOpenCv) {
  PatternSpec spec;
  spec.type = PatternSpec::Type::kCircles;
  spec.cols = 6;
  spec.rows = 6;
  spec.spacing = 0.03;
  CalibrationProblem problem;
  for (const auto& p : patternPoints(spec)) problem.object_points.emplace_back(p.x, p.y, p.z);
  for (int i = 1; i <= 4; ++i) {
    const std::string path = std::string(kDir) + "grid36-0" + std::to_string(i) + ".pgm";
    if (!std::filesystem::exists(path)) GTEST_SKIP() << "missing " << path << " (package visp-images-data)";
    const PatternDetection d = detectPatternInFile(path, spec);
    ASSERT_TRUE(d.found) << path << ": " << d.reason;
    EXPECT_EQ(d.width, 640u);
    EXPECT_EQ(d.height, 480u);
    problem.width = d.width;
    problem.height = d.height;
    problem.views.push_back({path, d.points, true, ""});
  }
  CalibrationOptions opt;
  opt.model = CameraModelKind::kPerspective;
  const CalibrationResult r = calibrate(problem, opt);

  // OpenCV on the same detections, without distortion.
  std::vector<std::vector<cv::Point3f>> obj;
  std::vector<std::vector<cv::Point2f>> img;
  for (const auto& v : problem.views) {
    std::vector<cv::Point3f> o;
    std::vector<cv::Point2f> q;
    for (size_t j = 0; j < v.points.size(); ++j) {
      o.emplace_back(problem.object_points[j].x(), problem.object_points[j].y(), 0.0f);
      q.emplace_back(v.points[j].x(), v.points[j].y());
    }
    obj.push_back(o);
    img.push_back(q);
  }
  cv::Mat K, dist, rvecs, tvecs;
  std::vector<cv::Mat> rv, tv;
  const int flags = cv::CALIB_ZERO_TANGENT_DIST | cv::CALIB_FIX_K1 | cv::CALIB_FIX_K2 | cv::CALIB_FIX_K3;
  const double cv_rms_returned =
      cv::calibrateCamera(obj, img, cv::Size(640, 480), K, dist, rv, tv, flags,
                          cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 200, 1e-12));
  // rms recomputed with the same definition as ours: sqrt(mean over points of |residual|^2).
  double s = 0;
  int n = 0;
  for (size_t v = 0; v < obj.size(); ++v) {
    std::vector<cv::Point2f> proj;
    cv::projectPoints(obj[v], rv[v], tv[v], K, dist, proj);
    for (size_t j = 0; j < proj.size(); ++j, ++n) s += std::pow(cv::norm(proj[j] - img[v][j]), 2);
  }
  const double cv_rms = std::sqrt(s / n);
  const double cpx = K.at<double>(0, 0), cpy = K.at<double>(1, 1), cu0 = K.at<double>(0, 2),
               cv0 = K.at<double>(1, 2);
  std::printf("semvs:  px %.3f py %.3f u0 %.3f v0 %.3f rms %.5f (%d iterations)\n", r.px, r.py, r.u0, r.v0,
              r.rms_px, r.summary.iterations);
  std::printf("OpenCV: px %.3f py %.3f u0 %.3f v0 %.3f rms %.5f (returned %.5f)\n", cpx, cpy, cu0, cv0,
              cv_rms, cv_rms_returned);
  for (const auto& p : r.intrinsics) std::printf("  %s +- %.3f\n", p.name.c_str(), p.std);
  EXPECT_NEAR(r.px / cpx, 1.0, 0.01);
  EXPECT_NEAR(r.py / cpy, 1.0, 0.01);
  EXPECT_NEAR(r.u0 / cu0, 1.0, 0.01);
  EXPECT_NEAR(r.v0 / cv0, 1.0, 0.01);
  EXPECT_LE(r.rms_px, cv_rms + 0.01);
}

}  // namespace
}  // namespace semvs
