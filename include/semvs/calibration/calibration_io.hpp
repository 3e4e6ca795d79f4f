#pragma once
// Calibration files (docs/calibration.md, "file formats"): calib.yaml (model, parameters, image size), a ViSP
// camera XML for the perspective model (loaded by vpXmlParserCamera), and the JSON report of a run. Every
// file is written atomically (semvs/io/atomic_file.hpp): on failure the previous file is untouched.

#include "semvs/calibration/calibrator.hpp"
#include "semvs/calibration/model_selection.hpp"

#include <string>

namespace semvs {

// What calib.yaml holds.
struct CalibrationFile {
  CameraModelKind model = CameraModelKind::kParallel;
  unsigned width = 0, height = 0;
  double px = 0, py = 0, u0 = 0,
         v0 = 0;  // parallel: pixels per metre (u0, v0 fixed at the centre); perspective: pixels
  DistortionModel distortion_model = DistortionModel::kNone;
  Distortion distortion;
  double rms_px = 0;
  double magnification = 0;  // 0: not given
  std::string visp_xml;      // perspective: the ViSP camera file beside it (file name), else empty

  static CalibrationFile from(const CalibrationResult& r, double magnification = 0);
};

void saveCalibrationYaml(const CalibrationFile& file, const std::string& path);
// Strict: unknown, missing or non-finite keys throw semvs::Error naming the file and the key.
CalibrationFile loadCalibrationYaml(const std::string& path);

// ViSP camera XML with the camera `camera_name`: the model without distortion and, for the radial model, also
// ViSP's model with distortion (kud, kdu). Skew and spiral terms have no ViSP equivalent: with full
// distortion only the model without distortion is written and the XML says so. Throws semvs::Error for the
// parallel model (ViSP's camera parameters are perspective).
void saveVispCameraXml(const CalibrationResult& r, const std::string& path,
                       const std::string& camera_name = "semvs");

// The report of a run as JSON text: model, px, py, u0, v0 (null for the parallel model, whose principal
// point is fixed; see distortion_centre), distortion {k, skew, s1, s2}, rms_px, views [{image, used, reason,
// rms_px, outlier (view_outliers.hpp), pose [x, y, z, rx_deg, ry_deg, rz_deg], pose_std, points_px}], std (one entry per estimated
// parameter; per view in pose_std), px_over_M, py_over_M when the magnification is given, and
// model_comparison when `comparison` is given. Non-finite numbers are written as null.
std::string calibrationReportJson(const CalibrationResult& r, const ModelComparison* comparison = nullptr,
                                  double magnification = 0);

}  // namespace semvs
