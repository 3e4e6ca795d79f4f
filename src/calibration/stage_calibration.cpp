#include "semvs/calibration/stage_calibration.hpp"

#include "semvs/calibration/linear_initialization.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"

#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <Eigen/SVD>

#include <cmath>
#include <limits>
#include <memory>
#include <sstream>

namespace semvs {

namespace {

// R = Rz(rz) Ry(ry) Rx(rx) (core/pose.hpp) for Ceres' jets; R is row-major 3x3.
template <typename T>
void rotationXyzFixed(const T* a, T* R) {
  using std::cos;
  using std::sin;
  const T cx = cos(a[0]), sx = sin(a[0]), cy = cos(a[1]), sy = sin(a[1]), cz = cos(a[2]), sz = sin(a[2]);
  R[0] = cz * cy, R[1] = cz * sy * sx - sz * cx, R[2] = cz * sy * cx + sz * sx;
  R[3] = sz * cy, R[4] = sz * sy * sx + cz * cx, R[5] = sz * sy * cx - cz * sx;
  R[6] = -sy, R[7] = cy * sx, R[8] = cy * cx;
}

template <typename T>
void transform(const T* pose, const T* X, T* out) {
  T R[9];
  rotationXyzFixed(pose + 3, R);
  for (int r = 0; r < 3; ++r) out[r] = R[3 * r] * X[0] + R[3 * r + 1] * X[1] + R[3 * r + 2] * X[2] + pose[r];
}

// One corner of one view: the metric image position (distortion removed) against
// P (cMf FMp pMo oX), in pixels through px, py so that the residual's unit is the detector's.
struct CornerResidual {
  Eigen::Matrix4d FMp;
  Eigen::Vector3d oX;
  Eigen::Vector2d observed;  // metres in the image plane
  double px, py;

  template <typename T>
  bool operator()(const T* cMf, const T* pMo, T* residual) const {
    const T X[3] = {T(oX.x()), T(oX.y()), T(oX.z())};
    T pX[3], fX[3], cX[3];
    transform(pMo, X, pX);
    for (int r = 0; r < 3; ++r)
      fX[r] = T(FMp(r, 0)) * pX[0] + T(FMp(r, 1)) * pX[1] + T(FMp(r, 2)) * pX[2] + T(FMp(r, 3));
    transform(cMf, fX, cX);
    residual[0] = T(px) * (T(observed.x()) - cX[0]);
    residual[1] = T(py) * (T(observed.y()) - cX[1]);
    return true;
  }
};

std::array<double, 6> toParameters(const vpHomogeneousMatrix& M) {
  const StagePose p = toStagePose(M);
  return {p.x, p.y, p.z, deg2rad(p.rx_deg), deg2rad(p.ry_deg), deg2rad(p.rz_deg)};
}

vpHomogeneousMatrix fromParameters(const double* a) {
  return toHomogeneous({a[0], a[1], a[2], rad2deg(a[3]), rad2deg(a[4]), rad2deg(a[5])});
}

Eigen::Matrix3d rotationOf(const vpHomogeneousMatrix& M) {
  return toEigen(M).topLeftCorner<3, 3>();
}

Eigen::Matrix3d nearestRotation(const Eigen::Matrix3d& A) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(A, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
  return svd.matrixU() * D * svd.matrixV().transpose();
}

vpHomogeneousMatrix homogeneous(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topLeftCorner<3, 3>() = R;
  M.topRightCorner<3, 1>() = t;
  return toVisp(M);
}

// Metric image positions (cX, cY) of a view's pixels, the camera's distortion removed.
std::vector<Eigen::Vector2d> metric(const CameraModel& camera, const std::vector<Eigen::Vector2d>& points) {
  std::vector<Eigen::Vector2d> out;
  out.reserve(points.size());
  for (const auto& uv : points) out.push_back(camera.backProject(uv));
  return out;
}

// The first two rows of R_cf from the image shifts of the pure-translation views (the start, see the
// header): shift_i = P R_cf (t_i - t_ref), least squares over the views, the third row their cross product.
Eigen::Matrix3d rotationFromTranslations(const std::vector<Eigen::Vector3d>& steps,
                                         const std::vector<Eigen::Vector2d>& shifts) {
  Eigen::MatrixXd T(steps.size(), 3), S(shifts.size(), 2);
  for (size_t i = 0; i < steps.size(); ++i) T.row(i) = steps[i].transpose(), S.row(i) = shifts[i].transpose();
  const Eigen::MatrixXd rows = T.colPivHouseholderQr().solve(S);  // 3 x 2: the rows' transposes
  const Eigen::Vector3d r0 = rows.col(0), r1 = rows.col(1);
  Eigen::Matrix3d R;
  R.row(0) = r0.transpose();
  R.row(1) = r1.transpose();
  R.row(2) = r0.cross(r1).transpose();
  return nearestRotation(R);
}

// Translations t_cf (x, y; z = 0) and t_po from the views' image positions of the pattern origin:
// xy_i = P (R_cf (R_fp_i t_po + t_fp_i)) + t_cf,xy, linear in (t_cf,x, t_cf,y, t_po).
void startTranslations(const Eigen::Matrix3d& Rcf, const std::vector<Eigen::Matrix4d>& FMp,
                       const std::vector<Eigen::Vector2d>& origin_xy, Eigen::Vector3d* tcf,
                       Eigen::Vector3d* tpo) {
  const int n = static_cast<int>(FMp.size());
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(2 * n, 5);
  Eigen::VectorXd b(2 * n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Matrix3d M = Rcf * FMp[i].topLeftCorner<3, 3>();
    const Eigen::Vector3d c = Rcf * FMp[i].topRightCorner<3, 1>();
    for (int r = 0; r < 2; ++r) {
      A(2 * i + r, r) = 1;
      A.block<1, 3>(2 * i + r, 2) = M.row(r);
      b(2 * i + r) = origin_xy[i](r) - c(r);
    }
  }
  const Eigen::VectorXd x = A.colPivHouseholderQr().solve(b);
  *tcf = Eigen::Vector3d(x(0), x(1), 0);
  *tpo = x.segment<3>(2);
}

struct Solution {
  std::array<double, 6> cf{}, po{};
  double cost = std::numeric_limits<double>::infinity();
  int iterations = 0;
  std::string termination;
};

// Refines *s in place (the problem keeps pointers to its parameters, for the covariance afterwards).
void refine(const StageCalibrationProblem& problem, const std::vector<std::vector<Eigen::Vector2d>>& obs,
            const std::vector<Eigen::Matrix4d>& FMp, const StageCalibrationOptions& o, ceres::Problem* cp,
            Solution* s) {
  for (size_t i = 0; i < problem.views.size(); ++i)
    for (size_t k = 0; k < problem.object_points.size(); ++k)
      cp->AddResidualBlock(
          new ceres::AutoDiffCostFunction<CornerResidual, 2, 6, 6>(new CornerResidual{
              FMp[i], problem.object_points[k], obs[i][k], problem.camera.px, problem.camera.py}),
          nullptr, s->cf.data(), s->po.data());
  // cMf's depth is not seen under parallel projection (the header): held at 0, set from the reference depth.
  cp->SetManifold(s->cf.data(), new ceres::SubsetManifold(6, {2}));
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = o.max_iterations;
  so.function_tolerance = 1e-12;
  so.parameter_tolerance = 1e-12;
  so.gradient_tolerance = 1e-14;
  so.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(so, cp, &summary);
  s->cost = summary.final_cost;
  s->iterations = static_cast<int>(summary.iterations.size());
  s->termination = summary.message;
}

// Covariance of cMf's (x, y, rx, ry, rz) from the solution's Jacobian, columns scaled to unit norm before the
// inversion (metres and radians differ by 1e3..1e6), times the residual variance.
std::array<double, 6> cMfStd(ceres::Problem* cp, const Solution& s, int observations) {
  ceres::CRSMatrix crs;
  double cost = 0;
  ceres::Problem::EvaluateOptions eo;
  eo.parameter_blocks = {const_cast<double*>(s.cf.data()), const_cast<double*>(s.po.data())};
  cp->Evaluate(eo, &cost, nullptr, nullptr, &crs);
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(crs.num_rows, crs.num_cols);
  for (int r = 0; r < crs.num_rows; ++r)
    for (int k = crs.rows[r]; k < crs.rows[r + 1]; ++k) J(r, crs.cols[k]) = crs.values[k];
  const Eigen::VectorXd scale = J.colwise().norm().cwiseMax(1e-300).cwiseInverse();
  const Eigen::MatrixXd Js = J * scale.asDiagonal();
  const Eigen::MatrixXd H = Js.transpose() * Js;
  const Eigen::MatrixXd cov =
      scale.asDiagonal() * H.completeOrthogonalDecomposition().pseudoInverse() * scale.asDiagonal();
  const double dof = std::max(1, observations - crs.num_cols);
  const double variance = 2 * cost / dof;
  // Tangent columns of cMf: x, y, rx, ry, rz (z held constant).
  std::array<double, 6> out{};
  const int map[6] = {0, 1, -1, 2, 3, 4};
  for (int i = 0; i < 6; ++i) {
    if (map[i] < 0) continue;
    const double sd = std::sqrt(std::max(0.0, cov(map[i], map[i]) * variance));
    out[i] = i >= 3 ? rad2deg(sd) : sd;
  }
  return out;
}

void checkProblem(const StageCalibrationProblem& p) {
  if (p.camera.kind != CameraModelKind::kParallel)
    throw Error("stage calibration: the camera must be the parallel model (an SEM at about 500x and above)");
  p.camera.validate();
  if (p.views.size() < 4)
    throw Error("stage calibration: needs at least 4 views, got " + std::to_string(p.views.size()));
  if (p.object_points.size() < 4)
    throw Error("stage calibration: needs at least 4 pattern points, got " +
                std::to_string(p.object_points.size()));
  for (size_t i = 0; i < p.views.size(); ++i)
    if (p.views[i].points.size() != p.object_points.size())
      throw Error("stage calibration: view " + std::to_string(i) + " has " +
                  std::to_string(p.views[i].points.size()) + " points, expected " +
                  std::to_string(p.object_points.size()));
  if (p.reference_view < 0 || p.reference_view >= static_cast<int>(p.views.size()))
    throw Error("stage calibration: reference_view " + std::to_string(p.reference_view) + " is not a view");
  if (!std::isfinite(p.reference_depth) || !(p.reference_depth > 0))
    throw Error("stage calibration: reference_depth must be positive and finite");
  if (!std::isfinite(p.reference_depth_std) || p.reference_depth_std < 0)
    throw Error("stage calibration: reference_depth_std must be >= 0 and finite");
}

// cZ of the pattern plane on the optical axis (cX = cY = 0) for cMo.
double depthOnAxis(const vpHomogeneousMatrix& cMo) {
  const Eigen::Matrix4d E = toEigen(cMo);
  const Eigen::Vector3d n = E.block<3, 1>(0, 2), t = E.block<3, 1>(0, 3);
  return n.dot(t) / n.z();
}

}  // namespace

void StageCalibrationOptions::validate() const {
  if (max_iterations < 1) throw Error("stage calibration options: max_iterations must be >= 1");
  if (!(min_translation > 0) || !std::isfinite(min_translation))
    throw Error("stage calibration options: min_translation must be positive and finite");
  if (!(rotation_equal_tolerance > 0) || !std::isfinite(rotation_equal_tolerance))
    throw Error("stage calibration options: rotation_equal_tolerance must be positive and finite");
}

std::array<vpHomogeneousMatrix, 2> parallelViewPoses(const CameraModel& camera,
                                                     const std::vector<Eigen::Vector3d>& object_points,
                                                     const std::vector<Eigen::Vector2d>& points) {
  if (camera.kind != CameraModelKind::kParallel)
    throw Error("parallelViewPoses: the camera must be the parallel model");
  // The affine map of the metric image positions: [cX, cY] = N [X, Y] + t for a plane z = 0.
  const Eigen::Matrix<double, 2, 3> M = estimateAffine(object_points, metric(camera, points));
  const std::array<Eigen::Matrix3d, 2> R = orthographicRotations(M.leftCols<2>());
  const Eigen::Vector3d t(M(0, 2), M(1, 2), 0.0);
  return {homogeneous(R[0], t), homogeneous(R[1], t)};
}

StageCalibrationResult calibrateStage(const StageCalibrationProblem& problem,
                                      const StageCalibrationOptions& options) {
  options.validate();
  checkProblem(problem);
  const int n = static_cast<int>(problem.views.size()), ref = problem.reference_view;
  std::vector<std::vector<Eigen::Vector2d>> obs(n);
  std::vector<Eigen::Matrix4d> FMp(n);
  std::vector<std::array<vpHomogeneousMatrix, 2>> poses(n);
  std::vector<Eigen::Vector2d> origin_xy(n);
  for (int i = 0; i < n; ++i) {
    obs[i] = metric(problem.camera, problem.views[i].points);
    FMp[i] = toEigen(problem.views[i].FMp);
    poses[i] = parallelViewPoses(problem.camera, problem.object_points, problem.views[i].points);
    origin_xy[i] = toEigen(poses[i][0]).block<2, 1>(0, 3);
  }
  // The pure translations from the reference view.
  std::vector<Eigen::Vector3d> steps;
  std::vector<Eigen::Vector2d> shifts;
  const Eigen::Matrix3d Rref = FMp[ref].topLeftCorner<3, 3>();
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d step = FMp[i].topRightCorner<3, 1>() - FMp[ref].topRightCorner<3, 1>();
    const Eigen::AngleAxisd d(Rref.transpose() * FMp[i].topLeftCorner<3, 3>());
    if (i == ref || std::abs(d.angle()) > options.rotation_equal_tolerance ||
        step.norm() < options.min_translation)
      continue;
    steps.push_back(step);
    shifts.push_back(origin_xy[i] - origin_xy[ref]);
  }
  Eigen::MatrixXd T(steps.size(), 3);
  for (size_t i = 0; i < steps.size(); ++i) T.row(i) = steps[i].transpose() / steps[i].norm();
  if (steps.size() < 3 || Eigen::JacobiSVD<Eigen::MatrixXd>(T).singularValues()(2) < 0.1)
    throw Error(
        "stage calibration: needs views that differ from the reference view by pure translations "
        "along 3 independent directions (got " +
        std::to_string(steps.size()) + ")");
  const Eigen::Matrix3d Rcf = rotationFromTranslations(steps, shifts);
  Eigen::Vector3d tcf, tpo;
  startTranslations(Rcf, FMp, origin_xy, &tcf, &tpo);

  // The pattern's rotation in p from the reference view, on either of its two orthographic branches; the
  // stage's rotations between the views tell them apart, so both are refined and the lower cost kept.
  const int observations = 2 * n * static_cast<int>(problem.object_points.size());
  std::array<Solution, 2> solutions;
  std::array<std::unique_ptr<ceres::Problem>, 2> problems;
  for (int branch = 0; branch < 2; ++branch) {
    const Eigen::Matrix3d Rpo =
        FMp[ref].topLeftCorner<3, 3>().transpose() * Rcf.transpose() * rotationOf(poses[ref][branch]);
    solutions[branch].cf = toParameters(homogeneous(Rcf, tcf));
    solutions[branch].po = toParameters(homogeneous(nearestRotation(Rpo), tpo));
    problems[branch] = std::make_unique<ceres::Problem>();
    refine(problem, obs, FMp, options, problems[branch].get(), &solutions[branch]);
  }
  const int best_branch = solutions[1].cost < solutions[0].cost ? 1 : 0;
  const Solution& best = solutions[best_branch];
  ceres::Problem* best_problem = problems[best_branch].get();

  StageCalibrationResult r;
  r.cMf_std = cMfStd(best_problem, best, observations);
  r.cMf = fromParameters(best.cf.data());
  r.pMo = fromParameters(best.po.data());
  // The depth gauge: move c along its axis so that the reference view's plane is at the measured depth.
  const double dz = problem.reference_depth - depthOnAxis(r.cMf * problem.views[ref].FMp * r.pMo);
  r.cMf = vpHomogeneousMatrix(0, 0, dz, 0, 0, 0) * r.cMf;
  r.cMf_std[2] = problem.reference_depth_std;
  double sum = 0;
  r.view_rms_px.assign(n, 0.0);
  for (int i = 0; i < n; ++i) {
    const Eigen::Matrix4d cMo = toEigen(r.cMf) * FMp[i] * toEigen(r.pMo);
    double view_sum = 0;
    for (size_t k = 0; k < problem.object_points.size(); ++k) {
      const Eigen::Vector3d cX =
          cMo.topLeftCorner<3, 3>() * problem.object_points[k] + cMo.topRightCorner<3, 1>();
      const Eigen::Vector2d e(problem.camera.px * (obs[i][k].x() - cX.x()),
                              problem.camera.py * (obs[i][k].y() - cX.y()));
      view_sum += e.squaredNorm();
    }
    sum += view_sum;
    r.view_rms_px[i] = std::sqrt(view_sum / problem.object_points.size());
  }
  r.rms_px = std::sqrt(sum / (n * problem.object_points.size()));
  r.views = n;
  r.translation_views = static_cast<int>(steps.size());
  r.iterations = best.iterations;
  std::ostringstream msg;
  msg << "start from " << steps.size() << " pure translations; pattern branch " << best_branch
      << " of the reference view; " << best.termination;
  r.message = msg.str();
  return r;
}

}  // namespace semvs
