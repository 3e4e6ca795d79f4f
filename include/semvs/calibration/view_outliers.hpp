#pragma once
// Views that do not belong with the others (another camera, another magnification, a wrong detection): a
// used view is an outlier when its rms residual exceeds `factor` times the median of the used views' rms.
// The median, not the mean, so that one bad view cannot raise the bar that judges it.

#include "semvs/calibration/calibrator.hpp"

#include <cstddef>
#include <string>
#include <vector>

namespace semvs {

struct ViewOutliers {
  double factor = 3.0;
  double median_rms_px = 0;        // over the used views
  std::vector<std::size_t> views;  // indices into CalibrationResult::views, ascending
  bool contains(std::size_t i) const;
};

ViewOutliers findOutlierViews(const CalibrationResult& result, double factor = 3.0);

// "outlier: rms 8.1 px > 3 x the median 0.15 px" for view i of the result.
std::string outlierReason(const CalibrationResult& result, const ViewOutliers& outliers, std::size_t i);

}  // namespace semvs
