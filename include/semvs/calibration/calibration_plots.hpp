#pragma once
// Figures of a calibration (`semvs-calibrate --plots DIR`): per view, the image with the detected points and
// their residual vectors magnified; one summary plot of the rms residual per view.

#include "semvs/calibration/calibrator.hpp"

#include <opencv2/core/mat.hpp>

#include <string>
#include <vector>

namespace semvs {

class OutputSet;

// A magnification (1, 2 or 5 times a power of ten) that draws the largest residual of all used views about
// `target_px` long.
double residualMagnification(const CalibrationResult& r, double target_px = 40.0);

// The image (any type; converted to 8-bit colour) with the view's detected points (green) and its residual
// vectors observed - predicted, times `magnify` (red), and a caption.
cv::Mat renderResidualImage(const cv::Mat& image, const ViewResult& view, double magnify);

// Writes DIR/view_NN_residuals.png for every used view whose image (view.name) can be read, and
// DIR/residuals_per_view.png. Returns the files written. Throws semvs::Error if DIR cannot be created.
std::vector<std::string> saveCalibrationPlots(const CalibrationResult& r, const std::string& dir);
// The same files staged in `outputs` (io/output_set.hpp), which must declare them: calibrationPlotFiles.
std::vector<std::string> saveCalibrationPlots(const CalibrationResult& r, const std::string& dir,
                                              OutputSet& outputs);
// Every file saveCalibrationPlots may write into DIR for a run on `views` views.
std::vector<std::string> calibrationPlotFiles(const std::string& dir, size_t views);

}  // namespace semvs
