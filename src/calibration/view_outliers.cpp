#include "semvs/calibration/view_outliers.hpp"

#include "semvs/core/status.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace semvs {

bool ViewOutliers::contains(std::size_t i) const {
  return std::binary_search(views.begin(), views.end(), i);
}

ViewOutliers findOutlierViews(const CalibrationResult& result, double factor) {
  if (!(factor > 1) || !std::isfinite(factor)) throw Error("findOutlierViews: factor must be > 1");
  ViewOutliers o;
  o.factor = factor;
  std::vector<double> rms;
  for (const ViewResult& v : result.views)
    if (v.used) rms.push_back(v.rms_px);
  if (rms.empty()) return o;
  std::sort(rms.begin(), rms.end());
  const std::size_t n = rms.size();
  o.median_rms_px = n % 2 ? rms[n / 2] : 0.5 * (rms[n / 2 - 1] + rms[n / 2]);
  for (std::size_t i = 0; i < result.views.size(); ++i)
    if (result.views[i].used && result.views[i].rms_px > factor * o.median_rms_px) o.views.push_back(i);
  return o;
}

std::string outlierReason(const CalibrationResult& result, const ViewOutliers& outliers, std::size_t i) {
  char buf[160];
  std::snprintf(buf, sizeof buf, "outlier: rms %.3g px > %g x the median %.3g px of the views",
                result.views.at(i).rms_px, outliers.factor, outliers.median_rms_px);
  return buf;
}

}  // namespace semvs
