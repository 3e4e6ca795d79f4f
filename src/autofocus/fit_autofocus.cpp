#include "semvs/autofocus/fit_autofocus.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

namespace semvs {

void FitOptions::validate() const {
  scale.validate();
  if (!(bracket_step_dof > 0)) throw Error("FitOptions.bracket_step_dof must be > 0");
  if (!(bracket_growth >= 1)) throw Error("FitOptions.bracket_growth must be >= 1");
  if (!(max_range_dof > bracket_step_dof))
    throw Error("FitOptions.max_range_dof must exceed bracket_step_dof");
  if (!(refine_step_dof > 0)) throw Error("FitOptions.refine_step_dof must be > 0");
  if (!(tolerance_dof > 0)) throw Error("FitOptions.tolerance_dof must be > 0");
  if (max_refinements < 0) throw Error("FitOptions.max_refinements must be >= 0");
  if (!(refine_shrink > 0 && refine_shrink <= 1)) throw Error("FitOptions.refine_shrink must be in (0, 1]");
  if (!(min_window_dof >= 0)) throw Error("FitOptions.min_window_dof must be >= 0");
  probe.validate();
}

bool logQuadraticVertex(const std::vector<double>& x, const std::vector<double>& y, double* vertex) {
  if (x.size() != y.size() || x.size() < 3) return false;
  // Centre and scale x so that the normal equations are well conditioned at micrometre spacings on a
  // millimetre working distance.
  const auto [lo, hi] = std::minmax_element(x.begin(), x.end());
  const double c = 0.5 * (*lo + *hi), h = 0.5 * (*hi - *lo);
  if (!(h > 0)) return false;
  Eigen::MatrixXd A(x.size(), 3);
  Eigen::VectorXd b(x.size());
  for (size_t i = 0; i < x.size(); ++i) {
    if (!(y[i] > 0)) return false;
    const double u = (x[i] - c) / h;
    A(i, 0) = 1, A(i, 1) = u, A(i, 2) = u * u;
    b(i) = std::log(y[i]);
  }
  const Eigen::Vector3d p = A.colPivHouseholderQr().solve(b);
  if (!p.allFinite() || !(p(2) < 0)) return false;
  *vertex = c + h * (-p(1) / (2 * p(2)));
  return std::isfinite(*vertex);
}

namespace {

struct Point {
  double wd, s;
};

int argmaxSorted(const std::vector<Point>& p) {
  int k = 0;
  for (int i = 1; i < static_cast<int>(p.size()); ++i)
    if (p[i].s > p[k].s) k = i;
  return k;
}

}  // namespace

AutofocusResult fitAutofocus(Microscope& microscope, const FitOptions& options) {
  options.validate();
  const double dof = options.scale.resolve(microscope);
  FocusProbe probe(microscope, options.probe);
  const double w0 = microscope.workingDistance();
  std::vector<Point> pts;
  auto measure = [&](double wd) -> Status {
    double s = 0;
    const Status st = probe.measureAt(wd, &s);
    if (st) {
      pts.push_back({probe.trace().back().working_distance, s});
      std::sort(pts.begin(), pts.end(), [](const Point& a, const Point& b) { return a.wd < b.wd; });
    }
    return st;
  };
  auto outOfFrames = [&](double est) { return probe.finish(est, AutofocusStop::kFrameBudget, false); };

  // 1. Bracket the peak: a single frame does not tell the side of focus, so look both ways first.
  double step = options.bracket_step_dof * dof;
  for (double wd : {w0, w0 + step, w0 - step}) {
    if (!probe.budgetLeft()) return outOfFrames(probe.best().working_distance);
    const Status st = measure(wd);
    if (!st) return probe.fail(st);
  }
  const double lo = probe.clamp(w0 - options.max_range_dof * dof),
               hi = probe.clamp(w0 + options.max_range_dof * dof);
  for (;;) {
    const int k = argmaxSorted(pts);
    if (k > 0 && k + 1 < static_cast<int>(pts.size())) break;
    step *= options.bracket_growth;
    const double next = k == 0 ? std::max(lo, pts.front().wd - step) : std::min(hi, pts.back().wd + step);
    // At the search range (or the microscope's limit) the peak stays at the edge: fit what there is.
    if (next == pts.front().wd || next == pts.back().wd) break;
    if (!probe.budgetLeft()) return outOfFrames(pts[k].wd);
    const Status st = measure(next);
    if (!st) return probe.fail(st);
  }

  // 2. Fit the sharpest frame and its neighbours.
  auto fitAround = [&](double centre, double half_window, double* vertex) {
    std::vector<double> x, y;
    for (const Point& p : pts)
      if (std::abs(p.wd - centre) <= half_window) x.push_back(p.wd), y.push_back(p.s);
    if (x.size() < 3 || !logQuadraticVertex(x, y, vertex)) return false;
    // Interpolate only: keep the vertex inside the frames it was fitted on.
    *vertex = std::min(std::max(*vertex, *std::min_element(x.begin(), x.end())),
                       *std::max_element(x.begin(), x.end()));
    return true;
  };
  int k = argmaxSorted(pts);
  double est = pts[k].wd;
  if (k > 0 && k + 1 < static_cast<int>(pts.size())) {
    std::vector<double> x{pts[k - 1].wd, pts[k].wd, pts[k + 1].wd}, y{pts[k - 1].s, pts[k].s, pts[k + 1].s};
    double v = 0;
    if (logQuadraticVertex(x, y, &v)) est = std::min(std::max(v, x.front()), x.back());
  }
  probe.setEstimate(est);

  // 3. Refine with frames closer and closer around the estimate.
  double r = options.refine_step_dof * dof;
  for (int round = 0; round < options.max_refinements; ++round) {
    if (probe.frames() + 2 > options.probe.max_frames) return outOfFrames(est);
    for (double wd : {est - r, est + r}) {
      const Status st = measure(wd);
      if (!st) return probe.fail(st);
    }
    double v = est;
    if (!fitAround(est, std::max(2.01 * r, options.min_window_dof * dof), &v)) {
      // Degenerate (flat or noisy) window: fall back to the sharpest frame near the estimate.
      k = argmaxSorted(pts);
      v = pts[k].wd;
    }
    const double moved = std::abs(v - est);
    est = v;
    probe.setEstimate(est);
    if (moved < options.tolerance_dof * dof) return probe.finish(est, AutofocusStop::kConverged, true);
    r *= options.refine_shrink;
  }
  // Out of refinement rounds while the vertex still moved: the estimate stands, unconfirmed.
  return probe.finish(est, AutofocusStop::kFinished, options.max_refinements == 0);
}

}  // namespace semvs
