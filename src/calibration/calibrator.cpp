#include "semvs/calibration/calibrator.hpp"

#include "semvs/calibration/linear_initialization.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"

#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <Eigen/Geometry>

#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <sstream>

namespace semvs {

const char* toString(RobustLoss loss) {
  switch (loss) {
    case RobustLoss::kNone:
      return "none";
    case RobustLoss::kHuber:
      return "huber";
    case RobustLoss::kCauchy:
      return "cauchy";
  }
  return "?";
}

RobustLoss parseRobustLoss(const std::string& text) {
  if (text == "none") return RobustLoss::kNone;
  if (text == "huber") return RobustLoss::kHuber;
  if (text == "cauchy") return RobustLoss::kCauchy;
  throw Error("unknown robust loss '" + text + "': expected none, huber or cauchy");
}

void CalibrationOptions::validate() const {
  auto bad = [](const std::string& what) { throw Error("CalibrationOptions: " + what); };
  if (!(robust_loss_scale_px > 0) || !std::isfinite(robust_loss_scale_px))
    bad("robust_loss_scale_px must be > 0");
  if (max_iterations < 1) bad("max_iterations must be >= 1");
  if (!(function_tolerance >= 0) || !(parameter_tolerance >= 0) || !(gradient_tolerance >= 0))
    bad("tolerances must be >= 0");
  if (!tilt_direction_hint.allFinite() || tilt_direction_hint.norm() == 0)
    bad("tilt_direction_hint must be a finite non-zero 2-vector");
  if (!(significance_z > 0) || !(significance_px >= 0))
    bad("significance_z must be > 0, significance_px >= 0");
  if (!(degenerate_relative_std > 0)) bad("degenerate_relative_std must be > 0");
}

Eigen::Vector2d reproject(const CalibrationResult& result, const vpHomogeneousMatrix& cMo,
                          const Eigen::Vector3d& oX) {
  const Eigen::Matrix4d M = toEigen(cMo);
  const Eigen::Vector3d cX = M.topLeftCorner<3, 3>() * oX + M.topRightCorner<3, 1>();
  if (result.model == CameraModelKind::kParallel) return result.parallel().project(cX);
  return result.perspective().project(cX);
}

namespace {

// Internal units keep the normal equations well conditioned (the covariance is computed from them):
// lengths in L (the pattern's RMS radius), the parallel px, py as pixels per L, every intrinsic divided by
// its starting value, and distortion terms made dimensionless with the image half-diagonal R:
// k_n = k R^2, s_n = s R.
struct Scales {
  double L = 1;
  double R = 1;
  double intrinsic[4] = {1, 1, 1, 1};
};

Eigen::Matrix3d expSo3(const Eigen::Vector3d& w) {
  const double a = w.norm();
  if (a < 1e-300) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(a, w / a).toRotationMatrix();
}

Eigen::Vector3d logSo3(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

// Pose block: 6 doubles (t, angle-axis of R), cMo = [R t]. Tangent: the left perturbation
// cMo <- (exp(dtheta), dt) cMo, i.e. R <- exp(dtheta) R, t <- exp(dtheta) t + dt, whose first-order effect on
// a point is d(cX) = dt + dtheta x cX: exactly the perturbation of the camera module's dPose Jacobians. The
// residuals give Ceres that 2x6 tangent Jacobian in place of the ambient one and PlusJacobian is the identity
// (or, for the parallel model, the embedding that leaves tz out), so that Ceres' product J_ambient *
// PlusJacobian is the analytic tangent Jacobian. For the parallel model tz is not observable: the tangent has
// 5 dimensions and tz is kept at 0.
class LeftPoseManifold : public ceres::Manifold {
 public:
  explicit LeftPoseManifold(bool parallel) : parallel_(parallel) {}
  int AmbientSize() const override { return 6; }
  int TangentSize() const override { return parallel_ ? 5 : 6; }

  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    Eigen::Matrix<double, 6, 1> d;
    expand(delta, d.data());
    const Eigen::Matrix3d dR = expSo3(d.tail<3>());
    const Eigen::Matrix3d R = dR * expSo3(Eigen::Vector3d(x[3], x[4], x[5]));
    Eigen::Vector3d t = dR * Eigen::Vector3d(x[0], x[1], x[2]) + d.head<3>();
    if (parallel_) t.z() = 0;
    const Eigen::Vector3d w = logSo3(R);
    for (int i = 0; i < 3; ++i) {
      x_plus_delta[i] = t(i);
      x_plus_delta[3 + i] = w(i);
    }
    return true;
  }
  bool PlusJacobian(const double* /*x*/, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> J(jacobian, 6,
                                                                                         TangentSize());
    J = embedding();
    return true;
  }
  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    const Eigen::Matrix3d Ry = expSo3(Eigen::Vector3d(y[3], y[4], y[5]));
    const Eigen::Matrix3d Rx = expSo3(Eigen::Vector3d(x[3], x[4], x[5]));
    const Eigen::Matrix3d dR = Ry * Rx.transpose();
    const Eigen::Vector3d dt = Eigen::Vector3d(y[0], y[1], y[2]) - dR * Eigen::Vector3d(x[0], x[1], x[2]);
    const Eigen::Vector3d dw = logSo3(dR);
    Eigen::Matrix<double, 6, 1> d;
    d << dt, dw;
    int k = 0;
    for (int i = 0; i < 6; ++i)
      if (!(parallel_ && i == 2)) y_minus_x[k++] = d(i);
    return true;
  }
  bool MinusJacobian(const double* /*x*/, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> J(jacobian,
                                                                                         TangentSize(), 6);
    J = embedding().transpose();
    return true;
  }

 private:
  void expand(const double* delta, double* d6) const {
    int k = 0;
    for (int i = 0; i < 6; ++i) d6[i] = (parallel_ && i == 2) ? 0.0 : delta[k++];
  }
  Eigen::MatrixXd embedding() const {
    Eigen::MatrixXd E = Eigen::MatrixXd::Zero(6, TangentSize());
    int k = 0;
    for (int i = 0; i < 6; ++i)
      if (!(parallel_ && i == 2)) E(i, k++) = 1;
    return E;
  }
  bool parallel_;
};

// One point of one view: residual = predicted - observed (pixels). Blocks: intrinsics (2 for parallel:
// px, py; 4 for perspective), pose (6), and the distortion (4) when it is estimated. The pose block's
// rotation is relative to the view's starting rotation, R = exp(w) R_ref, so that w stays near 0: an SEM
// sees the pattern turned by about 180 deg about x, where an absolute angle-axis would wrap at pi.
class PointResidual : public ceres::CostFunction {
 public:
  PointResidual(CameraModelKind model, bool with_distortion, const Eigen::Vector3d& oX,
                const Eigen::Vector2d& uv, const Scales& scales, double u0, double v0,
                const Eigen::Matrix3d& R_ref)
      : model_(model),
        with_distortion_(with_distortion),
        R_ref_oX_(R_ref * oX),
        uv_(uv),
        s_(scales),
        u0_(u0),
        v0_(v0) {
    set_num_residuals(2);
    mutable_parameter_block_sizes()->push_back(model == CameraModelKind::kParallel ? 2 : 4);
    mutable_parameter_block_sizes()->push_back(6);
    if (with_distortion) mutable_parameter_block_sizes()->push_back(4);
  }

  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const double* in = parameters[0];
    const double* pose = parameters[1];
    const double px = in[0] * s_.intrinsic[0], py = in[1] * s_.intrinsic[1];
    if (!(px > 0) || !(py > 0)) return false;
    Distortion d;
    if (with_distortion_) {
      const double* k = parameters[2];
      d = Distortion{k[0] / (s_.R * s_.R), k[1], k[2] / s_.R, k[3] / s_.R};
    }
    const Eigen::Vector3d cX = expSo3(Eigen::Vector3d(pose[3], pose[4], pose[5])) * R_ref_oX_ +
                               Eigen::Vector3d(pose[0], pose[1], pose[2]);
    Eigen::Matrix<double, 2, 6> Jpose;
    Eigen::Matrix<double, 2, 4> Jin, Jdist;
    const bool want = jacobians != nullptr;
    Eigen::Vector2d uv;
    if (model_ == CameraModelKind::kParallel) {
      const ParallelProjection cam(px, py, u0_, v0_, d);
      uv = cam.project(cX, nullptr, want ? &Jpose : nullptr, want ? &Jin : nullptr, want ? &Jdist : nullptr);
    } else {
      if (!(cX.z() > 0)) return false;
      const PerspectiveProjection cam(px, py, in[2] * s_.intrinsic[2], in[3] * s_.intrinsic[3], d);
      uv = cam.project(cX, nullptr, want ? &Jpose : nullptr, want ? &Jin : nullptr, want ? &Jdist : nullptr);
    }
    residuals[0] = uv.x() - uv_.x();
    residuals[1] = uv.y() - uv_.y();
    if (!jacobians) return true;
    if (jacobians[0]) {
      const int n = model_ == CameraModelKind::kParallel ? 2 : 4;
      for (int r = 0; r < 2; ++r)
        for (int c = 0; c < n; ++c) jacobians[0][r * n + c] = Jin(r, c) * s_.intrinsic[c];
    }
    if (jacobians[1]) {
      for (int r = 0; r < 2; ++r)
        for (int c = 0; c < 6; ++c) jacobians[1][r * 6 + c] = Jpose(r, c);
    }
    if (with_distortion_ && jacobians[2]) {
      const double f[4] = {1 / (s_.R * s_.R), 1.0, 1 / s_.R, 1 / s_.R};
      for (int r = 0; r < 2; ++r)
        for (int c = 0; c < 4; ++c) jacobians[2][r * 4 + c] = Jdist(r, c) * f[c];
    }
    return true;
  }

 private:
  CameraModelKind model_;
  bool with_distortion_;
  Eigen::Vector3d R_ref_oX_;  // the object point turned by the view's reference rotation
  Eigen::Vector2d uv_;
  Scales s_;
  double u0_, v0_;
};

class ProgressCallback : public ceres::IterationCallback {
 public:
  explicit ProgressCallback(const std::function<void(const std::string&)>& f) : f_(f) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    std::ostringstream o;
    o.precision(12);
    o << "iteration " << s.iteration << ": cost " << s.cost << " |step| " << s.step_norm
      << (s.step_is_successful ? "" : " (step rejected)");
    f_(o.str());
    return ceres::SOLVER_CONTINUE;
  }

 private:
  const std::function<void(const std::string&)>& f_;
};

vpHomogeneousMatrix blockToPose(const double* p, double L, const Eigen::Matrix3d& R_ref) {
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topLeftCorner<3, 3>() = expSo3(Eigen::Vector3d(p[3], p[4], p[5])) * R_ref;
  M.topRightCorner<3, 1>() = Eigen::Vector3d(p[0], p[1], p[2]) * L;
  return toVisp(M);
}

}  // namespace

const char* toString(CalibrationStop stop) {
  switch (stop) {
    case CalibrationStop::kConverged:
      return "converged";
    case CalibrationStop::kNotConverged:
      return "not converged";
    case CalibrationStop::kDegenerateViews:
      return "degenerate views";
    case CalibrationStop::kRefinementFailed:
      return "refinement failed";
  }
  return "unknown";
}

bool CalibrationResult::ok() const {
  return summary.stop_reason == CalibrationStop::kConverged ||
         summary.stop_reason == CalibrationStop::kNotConverged;
}

std::string CalibrationResult::brief() const {
  if (!ok()) return summary.stop_message;
  int used = 0;
  for (const ViewResult& v : views) used += v.used;
  std::ostringstream os;
  os.precision(3);
  os << toString(summary.stop_reason) << ": " << toString(model) << ", rms " << rms_px << " px over " << used
     << " views (" << summary.iterations << " iterations)";
  return os.str();
}

namespace {

// A result that is not a camera: the views do not determine it, or the solver failed.
CalibrationResult stopped(CalibrationResult r, CalibrationStop why, const std::string& message) {
  r.summary.stop_reason = why;
  r.summary.stop_message = message;
  return r;
}

}  // namespace

CalibrationResult calibrate(const CalibrationProblem& problem, const CalibrationOptions& options) {
  options.validate();
  problem.validate(3);
  const auto t_start = std::chrono::steady_clock::now();
  const bool parallel = options.model == CameraModelKind::kParallel;
  const bool with_distortion = options.distortion != DistortionModel::kNone;
  const double cx = 0.5 * (problem.width - 1.0), cy = 0.5 * (problem.height - 1.0);

  Scales sc;
  {
    Eigen::Vector3d m = Eigen::Vector3d::Zero();
    for (const auto& p : problem.object_points) m += p;
    m /= problem.object_points.size();
    double r2 = 0;
    for (const auto& p : problem.object_points) r2 += (p - m).squaredNorm();
    sc.L = std::sqrt(r2 / problem.object_points.size());
    if (!(sc.L > 0)) throw Error("calibration: the pattern's object points are all at one place");
    sc.R = 0.5 * std::hypot(double(problem.width), double(problem.height));
  }
  std::vector<Eigen::Vector3d> oX(problem.object_points.size());
  for (size_t i = 0; i < oX.size(); ++i) oX[i] = problem.object_points[i] / sc.L;
  std::vector<int> used;
  std::vector<std::vector<Eigen::Vector2d>> pts;
  for (size_t i = 0; i < problem.views.size(); ++i)
    if (problem.views[i].used) {
      used.push_back(static_cast<int>(i));
      pts.push_back(problem.views[i].points);
    }
  const int n_used = static_cast<int>(used.size());

  CalibrationResult result;
  result.model = options.model;
  result.distortion_model = options.distortion;
  result.width = problem.width;
  result.height = problem.height;
  CalibrationSummary& summary = result.summary;

  // ---- linear start (poses in L units) ----
  LinearCalibration lin;
  if (parallel) {
    ParallelBranchRule rule;
    rule.tilt_direction_hint = options.tilt_direction_hint;
    if (!options.approximate_poses.empty()) {
      if (options.approximate_poses.size() != problem.views.size())
        throw Error("calibration: " + std::to_string(options.approximate_poses.size()) +
                    " approximate poses for " + std::to_string(problem.views.size()) + " views");
      for (int i : used) rule.approximate_poses.push_back(options.approximate_poses[i]);
    }
    lin = linearParallel(oX, pts, cx, cy, options.distortion == DistortionModel::kFull, rule);
    if (!lin.ok)
      return stopped(result, CalibrationStop::kDegenerateViews,
                     "calibration: degenerate views for the parallel model: " + lin.message);
  } else {
    lin = linearPerspective(oX, pts, cx, cy);
    if (!lin.ok) {
      if (!options.allow_parallel_start)
        return stopped(result, CalibrationStop::kDegenerateViews,
                       "calibration: degenerate views for the perspective model (" + lin.message +
                           "); tilt the pattern by different amounts or use the parallel model");
      // Start from the parallel solution seen from far away: px_persp = px_par * Z0, every view at depth Z0.
      CalibrationOptions po = options;
      po.model = CameraModelKind::kParallel;
      po.distortion = DistortionModel::kNone;
      po.compute_covariance = false;
      po.progress = nullptr;
      const CalibrationResult pr = calibrate(problem, po);
      if (!pr.ok()) return stopped(result, pr.summary.stop_reason, pr.summary.stop_message);
      const double Z0 = 1000.0;  // in L: about 1000 pattern radii
      LinearCalibration from;
      from.ok = true;
      from.px = pr.px * sc.L * Z0;
      from.py = pr.py * sc.L * Z0;
      from.u0 = cx;
      from.v0 = cy;
      for (int i : used) {
        Eigen::Matrix4d M = toEigen(pr.views[i].cMo);
        M.topRightCorner<3, 1>() /= sc.L;
        M(2, 3) = Z0;
        from.cMo.push_back(toVisp(M));
      }
      from.message = lin.message + "; started from the parallel solution at a depth of 1000 pattern radii";
      lin = from;
    }
  }
  summary.linear_start = lin.message;

  // ---- parameters ----
  double intr[4];
  if (parallel) {
    sc.intrinsic[0] = lin.px;
    sc.intrinsic[1] = lin.py;
    intr[0] = intr[1] = 1;
  } else {
    sc.intrinsic[0] = lin.px;
    sc.intrinsic[1] = lin.py;
    sc.intrinsic[2] = sc.intrinsic[3] = 1;
    intr[0] = intr[1] = 1;
    intr[2] = lin.u0;
    intr[3] = lin.v0;
  }
  double dist[4] = {0, options.distortion == DistortionModel::kFull ? lin.skew : 0.0, 0, 0};
  std::vector<Eigen::Matrix<double, 6, 1>> poses(n_used);
  std::vector<Eigen::Matrix3d> R_ref(n_used);
  for (int i = 0; i < n_used; ++i) {
    const Eigen::Matrix4d M = toEigen(lin.cMo[i]);
    poses[i] << M.topRightCorner<3, 1>(), 0, 0, 0;
    R_ref[i] = M.topLeftCorner<3, 3>();
  }

  ceres::Problem::Options problem_options;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem cp(problem_options);
  LeftPoseManifold pose_manifold(parallel);
  std::unique_ptr<ceres::Manifold> dist_manifold;
  std::unique_ptr<ceres::LossFunction> loss_storage;
  for (int i = 0; i < n_used; ++i) {
    for (size_t j = 0; j < oX.size(); ++j) {
      ceres::LossFunction* loss = nullptr;
      if (options.robust_loss == RobustLoss::kHuber)
        loss = new ceres::HuberLoss(options.robust_loss_scale_px);
      if (options.robust_loss == RobustLoss::kCauchy)
        loss = new ceres::CauchyLoss(options.robust_loss_scale_px);
      auto* cost = new PointResidual(options.model, with_distortion, oX[j], pts[i][j], sc, cx, cy, R_ref[i]);
      if (with_distortion)
        cp.AddResidualBlock(cost, loss, intr, poses[i].data(), dist);
      else
        cp.AddResidualBlock(cost, loss, intr, poses[i].data());
    }
    cp.SetManifold(poses[i].data(), &pose_manifold);
  }
  if (options.distortion == DistortionModel::kRadial) {
    dist_manifold = std::make_unique<ceres::SubsetManifold>(4, std::vector<int>{1, 2, 3});
    cp.SetManifold(dist, dist_manifold.get());
  }

  ceres::Solver::Options so;
  so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  so.linear_solver_type = ceres::DENSE_SCHUR;
  so.max_num_iterations = options.max_iterations;
  so.function_tolerance = options.function_tolerance;
  so.parameter_tolerance = options.parameter_tolerance;
  so.gradient_tolerance = options.gradient_tolerance;
  so.num_threads = 1;
  so.logging_type = ceres::SILENT;
  std::unique_ptr<ProgressCallback> callback;
  if (options.progress) {
    callback = std::make_unique<ProgressCallback>(options.progress);
    so.callbacks.push_back(callback.get());
  }
  ceres::Solver::Summary cs;
  ceres::Solve(so, &cp, &cs);
  summary.iterations = static_cast<int>(cs.iterations.size()) - 1;
  summary.initial_cost = cs.initial_cost;
  summary.final_cost = cs.final_cost;
  summary.termination = cs.message;
  summary.converged = cs.termination_type == ceres::CONVERGENCE;
  if (cs.termination_type == ceres::FAILURE || !std::isfinite(cs.final_cost))
    return stopped(result, CalibrationStop::kRefinementFailed,
                   "calibration: the refinement failed: " + cs.message);
  summary.stop_reason = summary.converged ? CalibrationStop::kConverged : CalibrationStop::kNotConverged;
  summary.stop_message = summary.termination;

  // ---- results in SI ----
  const double px_unit = parallel ? 1.0 / sc.L : 1.0;  // the parallel px, py are per L internally
  result.px = intr[0] * sc.intrinsic[0] * px_unit;
  result.py = intr[1] * sc.intrinsic[1] * px_unit;
  result.u0 = parallel ? cx : intr[2];
  result.v0 = parallel ? cy : intr[3];
  result.distortion = Distortion{dist[0] / (sc.R * sc.R), dist[1], dist[2] / sc.R, dist[3] / sc.R};

  const int n_intr = parallel ? 2 : 4;
  const int n_dist = options.distortion == DistortionModel::kFull ? 4 : (with_distortion ? 1 : 0);
  const int n_pose = parallel ? 5 : 6;
  result.num_parameters = n_intr + n_dist + n_used * n_pose;
  result.num_observations = 2 * n_used * static_cast<int>(oX.size());
  const int dof = result.num_observations - result.num_parameters;

  // ---- covariance (in the tangent spaces, internal units), scaled by the residual variance ----
  const double inf = std::numeric_limits<double>::infinity();
  Eigen::MatrixXd cov_intr = Eigen::MatrixXd::Constant(n_intr, n_intr, inf);
  Eigen::MatrixXd cov_dist = Eigen::MatrixXd::Constant(4, 4, inf);
  std::vector<Eigen::MatrixXd> cov_pose(n_used, Eigen::MatrixXd::Constant(n_pose, n_pose, inf));
  if (options.compute_covariance && dof > 0) {
    // Covariance sigma^2 (J^T J)^-1 from Ceres' tangent-space Jacobian at the solution. The columns are
    // scaled to unit norm first (Jacobi): ceres::Covariance works on the unscaled J^T J, whose reciprocal
    // condition number is about 1e-15 for a low-magnification perspective fit whose focal length is in fact
    // determined to 2 %, and it would call that rank deficient.
    ceres::Problem::EvaluateOptions eo;
    eo.parameter_blocks.push_back(intr);
    if (with_distortion) eo.parameter_blocks.push_back(dist);
    for (int i = 0; i < n_used; ++i) eo.parameter_blocks.push_back(poses[i].data());
    ceres::CRSMatrix crs;
    double cost = 0;
    cp.Evaluate(eo, &cost, nullptr, nullptr, &crs);
    Eigen::MatrixXd J = Eigen::MatrixXd::Zero(crs.num_rows, crs.num_cols);
    for (int r = 0; r < crs.num_rows; ++r)
      for (int q = crs.rows[r]; q < crs.rows[r + 1]; ++q) J(r, crs.cols[q]) = crs.values[q];
    Eigen::VectorXd scale(J.cols());
    for (int c = 0; c < J.cols(); ++c) {
      const double nrm = J.col(c).norm();
      scale(c) = nrm > 0 ? 1.0 / nrm : 0.0;
    }
    const Eigen::MatrixXd Js = J * scale.asDiagonal();
    const Eigen::MatrixXd A = Js.transpose() * Js;
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(A);
    const double lmax = es.eigenvalues().maxCoeff(), lmin = es.eigenvalues().minCoeff();
    const double rcond = lmax > 0 ? lmin / lmax : 0.0;
    summary.covariance_ok = scale.minCoeff() > 0 && rcond > 1e-12;
    std::ostringstream cm;
    if (summary.covariance_ok) {
      const double sigma2 = 2.0 * cs.final_cost / dof;
      const Eigen::MatrixXd C =
          scale.asDiagonal() *
          (es.eigenvectors() * es.eigenvalues().cwiseInverse().asDiagonal() * es.eigenvectors().transpose()) *
          scale.asDiagonal() * sigma2;
      int o = 0;
      cov_intr = C.block(o, o, n_intr, n_intr);
      o += n_intr;
      if (with_distortion) {
        cov_dist.setZero();
        if (n_dist == 4)
          cov_dist = C.block(o, o, 4, 4);
        else
          cov_dist(0, 0) = C(o, o);
        o += n_dist;
      }
      for (int i = 0; i < n_used; ++i, o += n_pose) cov_pose[i] = C.block(o, o, n_pose, n_pose);
      cm << "covariance from the column-scaled Jacobian at the solution (reciprocal condition " << rcond
         << ")";
    } else {
      cm << "the covariance is rank deficient (reciprocal condition " << rcond
         << " of the column-scaled normal equations): some parameters are not determined";
    }
    summary.covariance_message = cm.str();
  } else {
    summary.covariance_message = options.compute_covariance ? "no degrees of freedom left" : "not computed";
  }

  for (int c = 0; c < n_intr; ++c) {
    ParameterEstimate p;
    p.name = ParallelProjection::intrinsicName(c);
    const double unit = c < 2 ? sc.intrinsic[c] * px_unit : 1.0;
    p.value = c == 0 ? result.px : c == 1 ? result.py : c == 2 ? result.u0 : result.v0;
    p.std = std::sqrt(std::max(0.0, cov_intr(c, c))) * unit;
    if (!std::isfinite(cov_intr(c, c))) p.std = inf;
    result.intrinsics.push_back(p);
  }
  const double dist_unit[4] = {1 / (sc.R * sc.R), 1.0, 1 / sc.R, 1 / sc.R};
  const Eigen::Vector4d dvec = result.distortion.toVector();
  for (int c = 0; c < 4; ++c) {
    if (!with_distortion || (n_dist == 1 && c > 0)) continue;
    ParameterEstimate p;
    p.name = Distortion::parameterName(c);
    p.value = dvec(c);
    p.std = std::isfinite(cov_dist(c, c)) ? std::sqrt(std::max(0.0, cov_dist(c, c))) * dist_unit[c] : inf;
    // Largest displacement the term alone causes on the frame (corners: |a|, |b| <= w/2, h/2).
    const double a = 0.5 * problem.width, b = 0.5 * problem.height, r2 = a * a + b * b;
    const double disp[4] = {std::abs(p.value) * std::sqrt(r2) * r2, std::abs(p.value) * b,
                            std::abs(p.value) * r2, std::abs(p.value) * r2};
    p.significant = std::abs(p.value) > options.significance_z * p.std && disp[c] > options.significance_px;
    result.distortion_terms.push_back(p);
  }

  // ---- per view ----
  double ssr = 0;
  int k = 0;
  for (size_t vi = 0; vi < problem.views.size(); ++vi) {
    ViewResult vr;
    vr.name = problem.views[vi].name;
    vr.used = problem.views[vi].used;
    vr.reason = problem.views[vi].reason;
    if (vr.used) {
      vr.cMo = blockToPose(poses[k].data(), sc.L, R_ref[k]);
      vr.points = problem.views[vi].points;
      double s = 0;
      for (size_t j = 0; j < oX.size(); ++j) {
        const Eigen::Vector2d r = vr.points[j] - reproject(result, vr.cMo, problem.object_points[j]);
        vr.residuals.push_back(r);
        s += r.squaredNorm();
      }
      ssr += s;
      vr.rms_px = std::sqrt(s / oX.size());
      int c = 0;
      for (int d = 0; d < 6; ++d) {
        if (parallel && d == 2) continue;
        const double var = cov_pose[k](c, c);
        vr.pose_std(d) = std::isfinite(var) ? std::sqrt(std::max(0.0, var)) * (d < 3 ? sc.L : 1.0) : inf;
        ++c;
      }
      ++k;
    }
    result.views.push_back(vr);
  }
  result.rms_px = std::sqrt(ssr / (n_used * oX.size()));

  if (parallel) {
    summary.notes.push_back("u0, v0 fixed at the image centre; depth not observable (reported as 0)");
    // Frontal views alone do not fix px, py under a parallel projection: a larger px with every view tilted
    // about one axis gives the same image. (A rank-deficient covariance alone is not an error here: an
    // exactly frontal view's tilt is seen only at second order.)
    const double rel = std::max(result.relativeStd("px"), result.relativeStd("py"));
    if (options.compute_covariance && summary.covariance_ok && rel > options.degenerate_relative_std)
      return stopped(
          result, CalibrationStop::kDegenerateViews,
          "calibration: degenerate views for the parallel model: px, py are not determined (relative std " +
              std::to_string(100 * rel) + " %); tilt the pattern in different directions");
  }
  if (!parallel && !options.allow_parallel_start) {
    const double rel = std::max(result.relativeStd("px"), result.relativeStd("py"));
    if (!summary.covariance_ok || rel > options.degenerate_relative_std) {
      std::ostringstream msg;
      msg << "calibration: degenerate views for the perspective model: the focal length is not determined ("
          << (summary.covariance_ok ? "relative std of px, py " + std::to_string(100 * rel) + " %"
                                    : std::string("rank-deficient covariance"))
          << "); tilt the pattern by different amounts or use the parallel model";
      if (options.compute_covariance) return stopped(result, CalibrationStop::kDegenerateViews, msg.str());
    }
  }
  summary.solve_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return result;
}

}  // namespace semvs
