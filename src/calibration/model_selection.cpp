#include "semvs/calibration/model_selection.hpp"

#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

namespace semvs {

void ModelSelectionOptions::validate() const {
  if (!(max_relative_std > 0)) throw Error("ModelSelectionOptions: max_relative_std must be > 0");
  if (!(min_f > 0)) throw Error("ModelSelectionOptions: min_f must be > 0");
}

ModelComparison compareModels(const CalibrationProblem& problem, const CalibrationOptions& options,
                              const ModelSelectionOptions& selection) {
  selection.validate();
  ModelComparison c;
  // Both fits are judged here rather than refused inside calibrate(); the chosen one is checked at the end.
  CalibrationOptions po = options;
  po.model = CameraModelKind::kParallel;
  po.degenerate_relative_std = std::numeric_limits<double>::infinity();
  c.parallel = calibrate(problem, po);
  // A failure is the chosen result's stop reason (calibrator.hpp), not an exception. The parallel fit with
  // no degeneracy threshold fails only where its linear start does (or the solver): no model then.
  if (!c.parallel.ok()) {
    c.reason = "no model: " + c.parallel.brief();
    return c;
  }
  auto parallelFails = [&c](const std::string& why) {
    c.chosen = CameraModelKind::kParallel;
    c.parallel.summary.stop_reason = CalibrationStop::kDegenerateViews;
    c.parallel.summary.stop_message = why;
    return c;
  };

  CalibrationOptions so = options;
  so.model = CameraModelKind::kPerspective;
  so.allow_parallel_start = true;
  so.compute_covariance = true;
  so.approximate_poses.clear();
  c.perspective = calibrate(problem, so);
  c.perspective_ok = c.perspective.ok();
  if (!c.perspective_ok) c.perspective_failure = c.perspective.brief();
  const double inf = std::numeric_limits<double>::infinity();
  if (!c.perspective_ok) {
    c.focal_relative_std = c.depth_relative_std = inf;
    c.chosen = CameraModelKind::kParallel;
    c.reason = "parallel: the perspective fit failed (" + c.perspective_failure + ")";
    const double rel = std::max(c.parallel.relativeStd("px"), c.parallel.relativeStd("py"));
    if (options.compute_covariance && c.parallel.summary.covariance_ok &&
        rel > options.degenerate_relative_std)
      return parallelFails(
          "calibration: degenerate views for both models: the parallel fit does not determine px, py "
          "(relative std " +
          std::to_string(100 * rel) + " %) and the perspective fit failed");
    return c;
  }
  const CalibrationResult& P = c.perspective;
  c.focal_relative_std = std::max(P.relativeStd("px"), P.relativeStd("py"));
  if (!P.summary.covariance_ok) c.focal_relative_std = inf;
  c.depth_relative_std = 0;
  for (const auto& v : P.views) {
    if (!v.used) continue;
    const double z = toEigen(v.cMo)(2, 3);
    const double rel = z > 0 ? v.pose_std(2) / z : inf;
    c.depth_relative_std = std::max(c.depth_relative_std, std::isfinite(rel) ? rel : inf);
  }
  const double ssr_par = c.parallel.sumSquaredResiduals(), ssr_per = P.sumSquaredResiduals();
  const int dn = P.num_parameters - c.parallel.num_parameters;
  const int dof = P.num_observations - P.num_parameters;
  c.f_statistic = (dn > 0 && dof > 0 && ssr_per > 0) ? ((ssr_par - ssr_per) / dn) / (ssr_per / dof) : 0.0;

  std::ostringstream why;
  const bool determined =
      c.focal_relative_std < selection.max_relative_std && c.depth_relative_std < selection.max_relative_std;
  const bool better = c.f_statistic > selection.min_f;
  if (determined && better) {
    c.chosen = CameraModelKind::kPerspective;
    why << "perspective: it fits better (F = " << c.f_statistic << " > " << selection.min_f
        << ") and determines its focal terms and depths (relative std " << c.focal_relative_std << ", "
        << c.depth_relative_std << " < " << selection.max_relative_std << ")";
  } else {
    c.chosen = CameraModelKind::kParallel;
    why << "parallel: ";
    if (!determined)
      why << "the perspective fit's focal terms or depths are ill-determined (relative std "
          << c.focal_relative_std << ", " << c.depth_relative_std << " >= " << selection.max_relative_std
          << ")";
    if (!determined && !better) why << " and ";
    if (!better)
      why << "it does not fit significantly better (F = " << c.f_statistic << " <= " << selection.min_f
          << ")";
  }
  c.reason = why.str();
  if (c.chosen == CameraModelKind::kParallel && options.compute_covariance) {
    const double rel = std::max(c.parallel.relativeStd("px"), c.parallel.relativeStd("py"));
    if (c.parallel.summary.covariance_ok && rel > options.degenerate_relative_std)
      return parallelFails(
          "calibration: degenerate views for both models: the parallel fit does not determine px, py "
          "(relative std " +
          std::to_string(100 * rel) + " %) and " + c.reason.substr(10));
  }
  return c;
}

}  // namespace semvs
