#include "semvs/tracking/model_tracker.hpp"

#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"

#include <visp3/core/vpExponentialMap.h>
#include <visp3/core/vpVelocityTwistMatrix.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace semvs {
namespace {

using Matrix26 = Eigen::Matrix<double, 2, 6>;
using Matrix66 = Eigen::Matrix<double, 6, 6>;
using Vector6 = Eigen::Matrix<double, 6, 1>;

// d(left perturbation of cMo in c)/d(left perturbation of wMo in w): the twist transform cVw.
Matrix66 twistTransform(const vpHomogeneousMatrix& cMw) {
  const vpVelocityTwistMatrix V(cMw);
  Matrix66 E;
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 6; ++c) E(r, c) = V[r][c];
  }
  return E;
}

bool isPerspective(const TrackingCameraModel& m) {
  return std::holds_alternative<PerspectiveProjection>(m);
}

// Depth cZ where the line of sight of pixel uv meets the plane n . cX = d (NaN when parallel to it).
double depthOnPlane(const TrackingCameraModel& m, const Eigen::Vector2d& uv, const Eigen::Vector3d& n,
                    double d) {
  if (const auto* p = std::get_if<PerspectiveProjection>(&m)) {
    const Eigen::Vector2d x = p->backProject(uv);
    const double den = n.dot(Eigen::Vector3d(x.x(), x.y(), 1));
    return std::abs(den) < 1e-12 ? std::numeric_limits<double>::quiet_NaN() : d / den;
  }
  const Eigen::Vector2d x = std::get<ParallelProjection>(m).backProject(uv);
  if (std::abs(n.z()) < 1e-12) return std::numeric_limits<double>::quiet_NaN();
  return (d - n.x() * x.x() - n.y() * x.y()) / n.z();
}

bool insidePolygon(const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& p) {
  bool inside = false;
  for (std::size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
    const auto& a = poly[i];
    const auto& b = poly[j];
    if ((a.y() > p.y()) != (b.y() > p.y()) &&
        p.x() < (b.x() - a.x()) * (p.y() - a.y()) / (b.y() - a.y()) + a.x()) {
      inside = !inside;
    }
  }
  return inside;
}

// The image edge along the normal, searched as Yesin and Nelson do along the quasi-normal: the nearest of
// the eight pixel directions, so every sample is a pixel (no interpolation) and the search costs a few
// hundred byte reads. The profile is the mean of 2 h + 1 parallel pixel lines; the edge is the local
// maximum of |dI/dq| above the threshold, scored by its strength with a mild preference for small
// displacements and located to a fraction of a step by a parabola through its neighbours. The point found,
// on the search line, lies on the image edge whatever the angle between q and the true normal. Either
// polarity is taken, unless the previous cycle saw this part of the edge: then only the same polarity and
// a contrast within the tolerance of the one seen (ViSP's moving-edge likelihood test), so that a strong
// texture edge next to the model edge does not capture it.
bool searchEdge(const cv::Mat& image, const ModelTrackerOptions& o, ModelControlPoint& cp) {
  const int R = o.search_range_px;
  const int H = o.mask_half_width_px;
  const double angle = std::atan2(cp.normal.y(), cp.normal.x());
  const int octant = static_cast<int>(std::lround(angle / (0.25 * kPi))) & 7;
  static constexpr int kDx[8] = {1, 1, 0, -1, -1, -1, 0, 1};
  static constexpr int kDy[8] = {0, 1, 1, 1, 0, -1, -1, -1};
  const int qx = kDx[octant], qy = kDy[octant];
  const int tx = -qy, ty = qx;
  const int u0 = static_cast<int>(std::lround(cp.uv.x())), v0 = static_cast<int>(std::lround(cp.uv.y()));
  const std::ptrdiff_t step = image.step[0];
  const std::ptrdiff_t q = qy * step + qx, t = ty * step + tx;
  const unsigned char* centre = image.ptr<unsigned char>(v0) + u0;
  int profile[2 * 64 + 3];
  for (int k = -R - 1; k <= R + 1; ++k) {
    const unsigned char* p = centre + k * q - H * t;
    int sum = 0;
    for (int j = -H; j <= H; ++j, p += t) sum += *p;
    profile[k + R + 1] = sum;
  }
  const double scale = 0.5 / ((2 * H + 1) * std::hypot(qx, qy));  // grey levels per pixel
  double grad[2 * 64 + 1];
  for (int k = -R; k <= R; ++k) grad[k + R] = scale * (profile[k + R + 2] - profile[k + R]);
  int best = -1;
  double best_score = 0;
  for (int i = 1; i + 1 < 2 * R + 1; ++i) {
    const double g = std::abs(grad[i]);
    if (g < o.min_gradient || g < std::abs(grad[i - 1]) || g < std::abs(grad[i + 1])) continue;
    const double k = (i - R) / static_cast<double>(R);
    const double nearness = 1 - 0.25 * k * k;  // a candidate near the predicted edge is preferred
    double score = g * nearness;
    if (cp.reference_gradient != 0) {
      const double ratio = grad[i] / cp.reference_gradient;
      if (ratio < 1 - o.contrast_tolerance || ratio > 1 + o.contrast_tolerance) continue;
      // The candidate most like the edge seen before wins, not the strongest (ViSP's likelihood test):
      // a texture or silhouette edge within the tolerance but stronger does not capture the point.
      if (o.prefer_similar_contrast) score = nearness / (std::abs(1 - ratio) + 1e-3);
    }
    if (score > best_score) {
      best_score = score;
      best = i;
    }
  }
  if (best < 0) return false;
  const double gm = std::abs(grad[best - 1]), g0 = std::abs(grad[best]), gp = std::abs(grad[best + 1]);
  const double den = gm - 2 * g0 + gp;
  const double shift = den < 0 ? std::clamp(0.5 * (gm - gp) / den, -0.5, 0.5) : 0.0;
  const double along = best - R + shift;
  cp.measured = Eigen::Vector2d(u0 + along * qx, v0 + along * qy);
  cp.offset_px = (cp.measured - cp.uv).dot(cp.normal);
  cp.gradient = grad[best];
  return true;
}

double tukeyWeight(double r, double c) {
  const double u = r / c;
  return std::abs(u) >= 1 ? 0.0 : (1 - u * u) * (1 - u * u);
}

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

struct Row {
  double r = 0;
  Vector6 J = Vector6::Zero();
};

// Residual (signed pixel distance of the found edge point to the projected model edge, along the edge's
// normal) and its gradient with respect to a left perturbation of wMo in w.
Row residualRow(const TrackingCamera& cam, const Matrix66& cVw, const Eigen::Matrix4d& cMo,
                const ModelControlPoint& cp, double step_m) {
  const Eigen::Vector3d cA = cMo.topLeftCorner<3, 3>() * cp.oX + cMo.topRightCorner<3, 1>();
  const Eigen::Vector3d cB = cA + step_m * (cMo.topLeftCorner<3, 3>() * cp.oDirection);
  Matrix26 Ja, Jb;
  const Eigen::Vector2d a = projectPoint(cam.model, cA, &Ja);
  const Eigen::Vector2d b = projectPoint(cam.model, cB, &Jb);
  const Eigen::Vector2d& m = cp.measured;
  const Eigen::Vector2d d = b - a;
  const double L = d.norm();
  Row row;
  if (!(L > 1e-9)) return row;
  const Eigen::Vector2d dh = d / L;
  const Eigen::Vector2d nh(-dh.y(), dh.x());
  // r = nh . (a - m) is the distance of m to the line through a and b; moving a and b moves the line at m
  // as the point a + lambda (b - a), lambda = s / L (see docs/model-tracking.md).
  const double lambda = dh.dot(m - a) / L;
  row.r = nh.dot(a - m);
  const Eigen::Matrix<double, 1, 6> Jc = nh.transpose() * ((1 - lambda) * Ja + lambda * Jb);
  row.J = (Jc * cVw).transpose();
  return row;
}

// The residual rows of every matched control point of every view at pose wMo, in view and point order.
void matchedRows(const std::vector<TrackingCamera>& cameras, const std::vector<Matrix66>& cVw,
                 const std::vector<double>& step_m, const std::vector<ModelViewTrack>& views,
                 const vpHomogeneousMatrix& wMo, std::vector<Row>* rows) {
  rows->clear();
  for (std::size_t v = 0; v < cameras.size(); ++v) {
    const Eigen::Matrix4d cMo = toEigen(cameras[v].cMw * wMo);
    for (const auto& cp : views[v].points) {
      if (cp.matched) rows->push_back(residualRow(cameras[v], cVw[v], cMo, cp, step_m[v]));
    }
  }
}

// The robust scale of the residuals: 1.4826 times their median absolute value, floored.
double robustScale(const std::vector<Row>& rows, const ModelTrackerOptions& o) {
  std::vector<double> abs_r;
  abs_r.reserve(rows.size());
  for (const auto& row : rows) abs_r.push_back(std::abs(row.r));
  return std::max(1.4826 * median(abs_r), o.min_scale_px);
}

// The normal matrix with its columns scaled, D H D with D = diag(radius, 1), so that translation and
// rotation are conditioned alike; the degeneracy test, the step, the covariance and the weakest direction
// all read it.
struct ScaledNormal {
  ScaledNormal(const Matrix66& H, double radius) {
    Vector6 d;
    d << Eigen::Vector3d::Constant(radius), Eigen::Vector3d::Ones();
    D = d.asDiagonal();
    Hs = D * H * D;
    eig.compute(Hs);
  }
  // The views leave a direction (nearly) unconstrained.
  bool degenerate() const { return !(eig.eigenvalues()(0) > 1e-10 * eig.eigenvalues()(5)); }
  Matrix66 D;
  Matrix66 Hs;
  Eigen::SelfAdjointEigenSolver<Matrix66> eig;
};
}  // namespace

const char* toString(ModelTrackStatus status) {
  switch (status) {
    case ModelTrackStatus::kOk:
      return "ok";
    case ModelTrackStatus::kTooFewPoints:
      return "too few control points matched";
    case ModelTrackStatus::kNotConverged:
      return "not converged";
    case ModelTrackStatus::kDegenerate:
      return "degenerate: the views do not determine every degree of freedom";
  }
  return "unknown";
}

void ModelTrackerOptions::validate() const {
  const auto check = [](bool ok, const char* name, const char* expected) {
    if (!ok) throw Error(std::string("model tracker option ") + name + ": expected " + expected);
  };
  check(std::isfinite(sample_step_px) && sample_step_px >= 1 && sample_step_px <= 1000, "sample_step_px",
        "a step in [1, 1000] px");
  check(search_range_px >= 1 && search_range_px <= 64, "search_range_px", "an integer in [1, 64]");
  check(mask_half_width_px >= 0 && mask_half_width_px <= 16, "mask_half_width_px", "an integer in [0, 16]");
  check(std::isfinite(min_gradient) && min_gradient > 0, "min_gradient", "a positive gradient");
  check(std::isfinite(contrast_tolerance) && contrast_tolerance > 0, "contrast_tolerance",
        "a positive fraction");
  check(std::isfinite(corner_margin_px) && corner_margin_px >= 0, "corner_margin_px", "a margin >= 0");
  check(std::isfinite(face_angle_deg) && face_angle_deg > 0 && face_angle_deg <= 90, "face_angle_deg",
        "an angle in (0, 90] deg");
  check(std::isfinite(face_appear_deg) && face_appear_deg > 0 && face_appear_deg <= face_angle_deg,
        "face_appear_deg", "an angle in (0, face_angle_deg] deg");
  check(std::isfinite(near_clipping_m) && near_clipping_m > 0, "near_clipping_m", "a positive distance");
  check(max_iterations >= 1 && max_iterations <= 1000, "max_iterations", "an integer in [1, 1000]");
  check(std::isfinite(convergence_step) && convergence_step > 0, "convergence_step", "a positive step");
  check(std::isfinite(tukey_c) && tukey_c > 0, "tukey_c", "a positive constant");
  check(std::isfinite(min_scale_px) && min_scale_px > 0, "min_scale_px", "a positive scale");
  check(min_control_points >= 6, "min_control_points", "an integer >= 6 (six degrees of freedom)");
}

std::string ModelTrackResult::summary() const {
  const double st = std::sqrt(std::max(0.0, covariance.topLeftCorner<3, 3>().trace() / 3));
  const double sr = std::sqrt(std::max(0.0, covariance.bottomRightCorner<3, 3>().trace() / 3));
  char buf[200];
  std::snprintf(buf, sizeof buf, "%s: %d points, %d iterations, rms %.3g px, 1 sigma t %.3g m, r %.3g deg",
                toString(status), matched, iterations, residual_rms_px, st, rad2deg(sr));
  return buf;
}

Eigen::Matrix<double, 6, 1> poseDifference(const vpHomogeneousMatrix& wMo_a,
                                           const vpHomogeneousMatrix& wMo_b) {
  const vpHomogeneousMatrix d = wMo_a * wMo_b.inverse();
  const vpThetaUVector tu(d.getRotationMatrix());
  Vector6 e;
  e << d[0][3], d[1][3], d[2][3], tu[0], tu[1], tu[2];
  return e;
}

Eigen::Vector2d projectPoint(const TrackingCameraModel& model, const Eigen::Vector3d& cX, Matrix26* dPose) {
  return std::visit([&](const auto& m) { return m.project(cX, nullptr, dPose, nullptr, nullptr); }, model);
}

ModelTracker::ModelTracker(CaoModel model, std::vector<TrackingCamera> cameras, ModelTrackerOptions options)
    : model_(std::move(model)), cameras_(std::move(cameras)), options_(options) {
  options_.validate();
  if (cameras_.empty()) throw Error("model tracker: expected at least one camera");
}

std::vector<ModelControlPoint> ModelTracker::visibleControlPoints(int view, const vpHomogeneousMatrix& wMo,
                                                                  int width, int height,
                                                                  const std::vector<bool>* was_visible,
                                                                  std::vector<bool>* visible_faces) const {
  const TrackingCamera& cam = cameras_[view];
  const Eigen::Matrix4d cMo = toEigen(cam.cMw * wMo);
  const Eigen::Matrix3d R = cMo.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = cMo.topRightCorner<3, 1>();
  const bool perspective = isPerspective(cam.model);
  const ModelTrackerOptions& o = options_;

  std::vector<Eigen::Vector3d> cP(model_.points.size());
  std::vector<bool> in_front(model_.points.size(), true);
  for (std::size_t i = 0; i < cP.size(); ++i) {
    cP[i] = R * model_.points[i] + t;
    if (perspective) in_front[i] = cP[i].z() > o.near_clipping_m;
  }

  // Back-face culling: a face is kept when its outward normal is within the disappear angle (seen in the
  // previous cycle, or no previous cycle to go by) or the appear angle (not seen) of the direction to the
  // camera, from the face's centroid for a perspective view, -z for a parallel one.
  const double cos_disappear = std::cos(deg2rad(o.face_angle_deg));
  const double cos_appear = std::cos(deg2rad(o.face_appear_deg));
  const int num_faces = static_cast<int>(model_.faces.size());
  const bool history = was_visible != nullptr && static_cast<int>(was_visible->size()) == num_faces;
  std::vector<bool> visible(num_faces, false);
  std::vector<Eigen::Vector3d> normal(num_faces);
  std::vector<double> plane_d(num_faces);
  std::vector<std::vector<Eigen::Vector2d>> polygon(num_faces);
  for (int f = 0; f < num_faces; ++f) {
    const auto& face = model_.faces[f];
    normal[f] = R * model_.faceNormal(f);
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    bool front = true;
    for (int p : face) {
      centroid += cP[p];
      front = front && in_front[p];
    }
    centroid /= static_cast<double>(face.size());
    plane_d[f] = normal[f].dot(cP[face[0]]);
    const Eigen::Vector3d to_camera =
        perspective ? Eigen::Vector3d(-centroid.normalized()) : Eigen::Vector3d(0, 0, -1);
    const double cos_limit = !history || (*was_visible)[f] ? cos_disappear : cos_appear;
    visible[f] = front && normal[f].dot(to_camera) > cos_limit;
    if (visible[f]) {
      for (int p : face) polygon[f].push_back(projectPoint(cam.model, cP[p]));
    }
  }

  const double border = 1.5 * (o.search_range_px + o.mask_half_width_px) + 3;
  const double tolerance = 1e-6 * std::max(model_.radius(), 1e-12);
  std::vector<ModelControlPoint> points;
  for (int e = 0; e < static_cast<int>(model_.edges.size()); ++e) {
    const auto& edge = model_.edges[e];
    const bool seen = (edge.faces[0] < 0 && edge.faces[1] < 0) ||
                      (edge.faces[0] >= 0 && visible[edge.faces[0]]) ||
                      (edge.faces[1] >= 0 && visible[edge.faces[1]]);
    if (!seen || !in_front[edge.a] || !in_front[edge.b]) continue;
    const Eigen::Vector2d a = projectPoint(cam.model, cP[edge.a]);
    const Eigen::Vector2d b = projectPoint(cam.model, cP[edge.b]);
    const double length = (b - a).norm();
    const double usable = length - 2 * o.corner_margin_px;
    if (usable < 0) continue;
    const Eigen::Vector2d dir = (b - a) / length;
    const Eigen::Vector3d oA = model_.points[edge.a], oB = model_.points[edge.b];
    const int n = static_cast<int>(std::floor(usable / o.sample_step_px)) + 1;
    const double first = 0.5 * (length - (n - 1) * o.sample_step_px);
    for (int k = 0; k < n; ++k) {
      // The 3D point whose projection is at this image abscissa (exact for both models along a line).
      const double s = (first + k * o.sample_step_px) / length;
      double lambda = s;
      if (perspective) {
        // The image point at fraction s of the projected segment is the 3D point at lambda = s zA / (zB +
        // s (zA - zB)) of the 3D one (perspective division by the interpolated depth).
        const double za = cP[edge.a].z(), zb = cP[edge.b].z();
        lambda = s * za / (zb + s * (za - zb));
      }
      ModelControlPoint cp;
      cp.edge = e;
      cp.oX = oA + lambda * (oB - oA);
      cp.oDirection = (oB - oA).normalized();
      const Eigen::Vector3d cX = R * cp.oX + t;
      cp.uv = projectPoint(cam.model, cX);
      if (cp.uv.x() < border || cp.uv.y() < border || cp.uv.x() > width - 1 - border ||
          cp.uv.y() > height - 1 - border) {
        continue;
      }
      cp.normal = Eigen::Vector2d(-dir.y(), dir.x());
      // Depth test against every other visible face that covers the point.
      bool hidden = false;
      for (int f = 0; f < num_faces && !hidden; ++f) {
        if (!visible[f] || f == edge.faces[0] || f == edge.faces[1]) continue;
        if (!insidePolygon(polygon[f], cp.uv)) continue;
        const double z = depthOnPlane(cam.model, cp.uv, normal[f], plane_d[f]);
        hidden = std::isfinite(z) && z < cX.z() - tolerance;
      }
      if (!hidden) points.push_back(cp);
    }
  }
  if (visible_faces != nullptr) *visible_faces = visible;
  return points;
}

namespace {

// The signed gradient the previous cycle found nearest to each new control point on the same edge (within
// a tenth of the edge), from its points that were kept by the robust fit.
void setReferenceGradients(const CaoModel& model, const ModelViewTrack& previous,
                           std::vector<ModelControlPoint>& points) {
  for (auto& cp : points) {
    const auto& e = model.edges[cp.edge];
    double best = 0.1 * (model.points[e.b] - model.points[e.a]).norm();
    for (const auto& q : previous.points) {
      if (q.edge != cp.edge || !q.matched || q.weight <= 0) continue;
      const double d = (q.oX - cp.oX).norm();
      if (d < best) {
        best = d;
        cp.reference_gradient = q.gradient;
      }
    }
  }
}

}  // namespace

ModelTrackResult ModelTracker::track(const std::vector<cv::Mat>& images, const vpHomogeneousMatrix& wMo_prior,
                                     const ModelTrackResult* previous) const {
  if (images.size() != cameras_.size()) {
    throw Error("model tracker: expected " + std::to_string(cameras_.size()) + " images, got " +
                std::to_string(images.size()));
  }
  for (std::size_t v = 0; v < images.size(); ++v) {
    if (images[v].type() != CV_8UC1 || images[v].empty()) {
      throw Error("model tracker: image " + std::to_string(v) + ": expected a non-empty 8-bit grey image");
    }
  }
  const ModelTrackerOptions& o = options_;
  ModelTrackResult result;
  result.wMo = wMo_prior;
  result.views.resize(cameras_.size());

  // Control points at the prior pose and their image edges.
  std::vector<Matrix66> cVw(cameras_.size());
  std::vector<double> step_m(cameras_.size());
  const double radius = std::max(model_.radius(), 1e-12);
  const bool history = previous != nullptr && previous->views.size() == cameras_.size();
  for (std::size_t v = 0; v < cameras_.size(); ++v) {
    ModelViewTrack& view = result.views[v];
    view.points =
        visibleControlPoints(static_cast<int>(v), wMo_prior, images[v].cols, images[v].rows,
                             history ? &previous->views[v].visible_faces : nullptr, &view.visible_faces);
    cVw[v] = twistTransform(cameras_[v].cMw);
    step_m[v] = 0.01 * radius;
    if (history) setReferenceGradients(model_, previous->views[v], view.points);
    std::vector<bool> edge_seen(model_.edges.size(), false);
    for (auto& cp : view.points) {
      edge_seen[cp.edge] = true;
      cp.matched = searchEdge(images[v], o, cp);
      view.matched += cp.matched;
    }
    view.visible_edges = static_cast<int>(std::count(edge_seen.begin(), edge_seen.end(), true));
    result.matched += view.matched;
  }
  if (result.matched < o.min_control_points) {
    result.status = ModelTrackStatus::kTooFewPoints;
    return result;
  }

  // Robust Gauss-Newton on a left perturbation of wMo, all views in one system.
  vpHomogeneousMatrix wMo = wMo_prior;
  std::vector<Row> rows;
  result.status = ModelTrackStatus::kNotConverged;
  for (int it = 0; it < o.max_iterations; ++it) {
    matchedRows(cameras_, cVw, step_m, result.views, wMo, &rows);
    const double scale = robustScale(rows, o);
    Matrix66 H = Matrix66::Zero();
    Vector6 g = Vector6::Zero();
    for (const auto& row : rows) {
      const double w = tukeyWeight(row.r, o.tukey_c * scale);
      H.noalias() += (w * row.J) * row.J.transpose();
      g += w * row.r * row.J;
    }
    const ScaledNormal N(H, radius);
    result.iterations = it + 1;
    if (N.degenerate()) {
      result.status = ModelTrackStatus::kDegenerate;
      return result;
    }
    const Vector6 step_s = -N.Hs.ldlt().solve(N.D * g);
    const Vector6 delta = N.D * step_s;
    vpColVector xi(6);
    for (int k = 0; k < 6; ++k) xi[k] = delta[k];
    wMo = vpExponentialMap::direct(xi) * wMo;
    if (step_s.norm() < o.convergence_step) {
      result.status = ModelTrackStatus::kOk;
      break;
    }
  }
  result.wMo = wMo;

  // Final residuals and weights at the solution, the noise, the covariance and the resolvability.
  matchedRows(cameras_, cVw, step_m, result.views, wMo, &rows);
  const double scale = robustScale(rows, o);
  Matrix66 H = Matrix66::Zero();
  double sum_w = 0, sum_wr2 = 0;
  std::size_t k = 0;
  for (auto& view : result.views) {
    double view_w = 0, view_wr2 = 0;
    for (auto& cp : view.points) {
      if (!cp.matched) continue;
      const Row& row = rows[k++];
      cp.residual_px = row.r;
      cp.weight = tukeyWeight(row.r, o.tukey_c * scale);
      H += cp.weight * row.J * row.J.transpose();
      view_w += cp.weight;
      view_wr2 += cp.weight * row.r * row.r;
    }
    view.residual_rms_px = view_w > 0 ? std::sqrt(view_wr2 / view_w) : 0;
    sum_w += view_w;
    sum_wr2 += view_wr2;
  }
  result.residual_rms_px = sum_w > 0 ? std::sqrt(sum_wr2 / sum_w) : 0;
  result.noise_sigma_px = sum_w > 6 ? std::sqrt(sum_wr2 / (sum_w - 6)) : 0;
  const ScaledNormal N(H, radius);
  if (N.degenerate()) {
    result.status = ModelTrackStatus::kDegenerate;
    return result;
  }
  const double var = result.noise_sigma_px * result.noise_sigma_px;
  result.covariance = var * N.D * N.Hs.inverse() * N.D;

  Resolvability& res = result.resolvability;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> et(H.topLeftCorner<3, 3>());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> er(H.bottomRightCorner<3, 3>());
  for (int i = 0; i < 3; ++i) {
    res.translation_singular_values[i] = std::sqrt(std::max(0.0, et.eigenvalues()(2 - i)));
    res.translation_directions.col(i) = et.eigenvectors().col(2 - i);
    res.rotation_singular_values[i] = std::sqrt(std::max(0.0, er.eigenvalues()(2 - i)));
    res.rotation_directions.col(i) = er.eigenvectors().col(2 - i);
  }
  res.weakest_direction = N.eig.eigenvectors().col(0);
  res.weakest_sigma = result.noise_sigma_px / std::sqrt(N.eig.eigenvalues()(0));
  return result;
}

}  // namespace semvs
