#include "semvs/tracking/planar_pose_tracker.hpp"

#include "semvs/tracking/positions_velocity.hpp"

#include "semvs/core/status.hpp"
#include "semvs/features/photometric.hpp"

#include <visp3/core/vpExponentialMap.h>

#include <Eigen/Cholesky>
#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <cmath>
#include <deque>
#include <sstream>
#include <vector>

namespace semvs {

namespace {

// Parameters of one solve: the feature's twist (vx, vy, vz, wx, wy, wz; vz unseen under parallel
// projection) and the sample's velocity during the scan (vx, vy, m/s).
constexpr int kParams = 8;
using Matrix8 = Eigen::Matrix<double, kParams, kParams>;
using Vector8 = Eigen::Matrix<double, kParams, 1>;
// What is free: the provisional solve holds the tilts, the final one the velocity.
constexpr std::array<int, 5> kProvisional = {0, 1, 5, 6, 7};
constexpr std::array<int, 3> kProvisionalNoScan = {0, 1, 5};  // without the scan model: no velocity
constexpr std::array<int, 5> kFinal = {0, 1, 3, 4, 5};
constexpr std::array<int, 3> kFinalTiltsHeld = {0, 1, 5};  // a sample too little tilted to show them

vpHomogeneousMatrix translationZ(double z) {
  vpHomogeneousMatrix M;
  M[2][3] = z;
  return M;
}

Eigen::Vector3d transform(const vpHomogeneousMatrix& M, const Eigen::Vector3d& X) {
  return {M[0][0] * X.x() + M[0][1] * X.y() + M[0][2] * X.z() + M[0][3],
          M[1][0] * X.x() + M[1][1] * X.y() + M[1][2] * X.z() + M[1][3],
          M[2][0] * X.x() + M[2][1] * X.y() + M[2][2] * X.z() + M[2][3]};
}

// Bilinear interpolation of a CV_32F image, coordinates clamped to its pixel centres.
double bilinear(const cv::Mat& image, double u, double v) {
  u = std::clamp(u, 0.0, image.cols - 1.0);
  v = std::clamp(v, 0.0, image.rows - 1.0);
  const int x = std::min(static_cast<int>(u), image.cols - 2),
            y = std::min(static_cast<int>(v), image.rows - 2);
  const double fx = u - x, fy = v - y;
  const float* a = image.ptr<float>(y) + x;
  const float* b = image.ptr<float>(y + 1) + x;
  return (1 - fy) * ((1 - fx) * a[0] + fx * a[1]) + fy * ((1 - fx) * b[0] + fx * b[1]);
}

// The smallest rotation (SEM frame) that turns the sample normal of `from` onto the one of `to`.
vpRotationMatrix tiltBetween(const vpHomogeneousMatrix& from, const vpHomogeneousMatrix& to) {
  const Eigen::Vector3d a(from[0][2], from[1][2], from[2][2]), b(to[0][2], to[1][2], to[2][2]);
  const Eigen::Vector3d axis = a.cross(b);
  const double s = axis.norm(), angle = std::atan2(s, a.dot(b));
  if (s < 1e-15) return vpRotationMatrix();
  return vpRotationMatrix(vpThetaUVector(axis.x() / s * angle, axis.y() / s * angle, axis.z() / s * angle));
}

// M turned by R about `point` (SEM frame).
vpHomogeneousMatrix turnedAbout(const vpHomogeneousMatrix& M, const vpRotationMatrix& R,
                                const Eigen::Vector3d& point) {
  vpHomogeneousMatrix turn, to_origin, back;
  turn.insert(R);
  to_origin[0][3] = -point.x(), to_origin[1][3] = -point.y(), to_origin[2][3] = -point.z();
  back[0][3] = point.x(), back[1][3] = point.y(), back[2][3] = point.z();
  return back * turn * to_origin * M;
}

}  // namespace

void PlanarPoseTrackerOptions::validate() const {
  auto bad = [](const std::string& field, const std::string& expected) {
    throw Error("PlanarPoseTrackerOptions." + field + ": " + expected);
  };
  rigid.validate();
  if (max_iterations < 1 || max_iterations > 1000) bad("max_iterations", "must be in [1, 1000]");
  if (!(convergence_px > 0 && convergence_px < 1)) bad("convergence_px", "must be in (0, 1)");
  if (!(smoothing_sigma >= 0 && smoothing_sigma <= 8)) bad("smoothing_sigma", "must be in [0, 8] px");
  if (smoother_lag < 0 || smoother_lag > 2) bad("smoother_lag", "must be 0, 1 or 2 frames");
  if (!(velocity_step > 0 && velocity_step < 1)) bad("velocity_step", "must be in (0, 1) m/s");
  if (!(max_step_px > 0 && max_step_px <= 1000)) bad("max_step_px", "must be in (0, 1000] px");
  if (!(max_residual_ratio > 1)) bad("max_residual_ratio", "must be > 1");
  if (!(max_acceleration >= 0 && std::isfinite(max_acceleration)))
    bad("max_acceleration", "must be finite and >= 0 m/s^2");
  if (!(min_tilt_deg >= 0 && min_tilt_deg < 90)) bad("min_tilt_deg", "must be in [0, 90) deg");
}

std::string PlanarPoseResult::summary() const {
  const vpTranslationVector t = cMo.getTranslationVector();
  const vpRxyzVector r(cMo.getRotationMatrix());
  std::ostringstream out;
  out << "frame " << frame << (final ? "" : " (provisional)") << ", " << toString(status) << ": x "
      << t[0] * 1e6 << " um, y " << t[1] * 1e6 << " um, z " << t[2] * 1e6 << " um, rxyz " << r[0] * 180 / M_PI
      << ", " << r[1] * 180 / M_PI << ", " << r[2] * 180 / M_PI << " deg; velocity " << velocity.x() * 1e6
      << ", " << velocity.y() * 1e6 << " um/s; " << iterations << " steps, residual " << residual_rms
      << " grey levels";
  return out.str();
}

struct PlanarPoseTracker::Impl {
  CameraModel camera;
  ParallelProjection projection;  // the camera's, built once: the resampling projects every template pixel
  PlanarPoseTrackerOptions options;
  TemplateTracker rigid;
  cv::Rect rect;
  Eigen::Vector2d c0;
  // c*: the first frame's camera; c' is c* moved along its axis to the sample plane at the template
  // centre, the frame whose twist is solved (the rotations least coupled to the translations).
  vpHomogeneousMatrix cpMo, oMcp;
  DepthPlane plane;   // the sample plane in c'
  cv::Mat reference;  // CV_32F first frame
  // The reference over the template, smoothed, and the photometric
  // feature's interaction rows there (features/photometric.hpp), row-major over the rectangle.
  std::vector<float> ref_values, rows;
  // planePoint() of every template pixel, row-major: its back-projection undoes the distortion by
  // iterating, and the points stay fixed from the first frame on.
  std::vector<Eigen::Vector3d> plane_points;
  cv::Mat frame_f32, blur_tmp, ref_blurred;
  Eigen::Vector3d oCentre;  // the sample point under the template centre
  bool depth_given = false;
  double depth = 0, depth_std = 0;

  struct Frame {
    int index = 0;
    cv::Mat smoothed;
    double scan_start = 0, timestamp = 0, mid = 0;
    vpColVector twist = vpColVector(6, 0.0);  // of the sample in c during the scan (m/s, rad/s)
    PlanarPoseResult provisional;
    vpRotationMatrix corrected;  // the tilt corrections applied to the predictions up to this frame's
  };
  std::deque<Frame> pending;  // waiting for their final solve
  // The frames' mid-scan times, scan starts and template-centre positions (nan: lost), the reference
  // first, at rest.
  PositionTrack track;
  vpHomogeneousMatrix last_pose;  // the last provisional pose
  // The final solves' tilt corrections: all of them applied to the predictions so far, and the part of the
  // last one the next prediction still has to apply (a final solve measures the tilt against a provisional
  // frame that may not have had the corrections since).
  vpRotationMatrix corrected, correction;
  vpColVector last_twist = vpColVector(6, 0.0);
  double last_mid = 0;
  double residual_level = 0;  // grey levels: the running mean of the converged frames' residuals
  bool tilts_seen = true;     // the sample is tilted enough for rx, ry to show (min_tilt_deg)
  int frames = 0;
  std::deque<PlanarPoseResult> finals;
  std::vector<cv::Mat> spare;  // smoothed-frame buffers for reuse

  Eigen::Vector2d project(const vpHomogeneousMatrix& M, const Eigen::Vector3d& X) const {
    return projection.project(transform(M, X));
  }
  // The sample point a first-frame pixel shows, in c'.
  Eigen::Vector3d planePoint(double u, double v) const {
    const Eigen::Vector2d xy = projection.backProject({u, v});
    return {xy.x(), xy.y(), plane.depth(xy.x(), xy.y(), CameraModelKind::kParallel)};
  }
  Eigen::Vector2d centreOf(const vpHomogeneousMatrix& M) const { return transform(M, oCentre).head<2>(); }

  void buildFeature() {
    cv::Mat tmp;
    blurVariance(reference, options.smoothing_sigma * options.smoothing_sigma, &tmp, &ref_blurred);
    PhotometricOptions o;
    o.gradient = GradientSource::kDesired;
    o.border = 3;
    o.roi = rect;
    const PhotometricReference feature(ref_blurred, camera, plane, o);
    vpMatrix L;
    vpColVector e;
    feature.interaction(ref_blurred, &L, &e);
    const cv::Rect region = feature.region();
    if (region != rect) throw Error("PlanarPoseTracker: the template must lie 3 px inside the frame");
    rows.resize(static_cast<size_t>(L.getRows()) * 6);
    ref_values.resize(L.getRows());
    for (unsigned k = 0; k < L.getRows(); ++k) {
      for (int j = 0; j < 6; ++j) rows[6 * k + j] = static_cast<float>(L[k][j]);
      const int y = rect.y + static_cast<int>(k) / rect.width, x = rect.x + static_cast<int>(k) % rect.width;
      const auto I = [&](int dy, int dx) { return ref_blurred.at<float>(y + dy, x + dx); };
      ref_values[k] = I(0, 0);
    }
  }

  void smoothFrame(const cv::Mat& frame, cv::Mat* out) {
    frame.convertTo(frame_f32, CV_32F);
    blurVariance(frame_f32, options.smoothing_sigma * options.smoothing_sigma, &blur_tmp, out);
  }

  // The normal equations of e = W - I* over the template, W the frame resampled into the first frame's
  // geometry through pose M (bilinear in double: cv::remap rounds positions to 1/32 px, a step the tilts'
  // 0.01 px signal cannot live with; the frame was smoothed before, so that bilinear resampling blurs it
  // alike at every sub-pixel phase), each line where the sample was when the scan reached it at `twist`.
  // Columns 0-5: the feature's rows (the first frame's gradient: constant, inverse compositional);
  // 6, 7: the velocity, from the same gradient carried through the warp's local Jacobian.
  void normalEquations(const Frame& f, const vpHomogeneousMatrix& M, const vpColVector& twist, Matrix8* H,
                       Vector8* g, double* sse) const {
    const vpHomogeneousMatrix McP = M * oMcp;
    const double T = f.timestamp - f.scan_start, a = T / camera.height;
    const bool scan = options.scan_motion && T > 0;
    const double tau0 = f.scan_start + 0.5 * a - f.mid;
    const Eigen::Vector3d v(twist[0], twist[1], twist[2]), w(twist[3], twist[4], twist[5]);
    const Eigen::Vector3d Xc = transform(M, oCentre);
    // B = A^-T, A = d(frame pixel) / d(first-frame pixel) at the template centre.
    const Eigen::Vector2d u00 = projection.project(transform(McP, planePoint(c0.x(), c0.y())));
    Eigen::Matrix2d A;
    A.col(0) = projection.project(transform(McP, planePoint(c0.x() + 1, c0.y()))) - u00;
    A.col(1) = projection.project(transform(McP, planePoint(c0.x(), c0.y() + 1))) - u00;
    const Eigen::Matrix2d B = A.inverse().transpose();
    H->setZero();
    g->setZero();
    *sse = 0;
    double J[kParams];
    J[2] = 0;
    size_t k = 0;
    for (int r = 0; r < rect.height; ++r)
      for (int c = 0; c < rect.width; ++c, ++k) {
        const Eigen::Vector3d X = transform(McP, plane_points[k]);
        Eigen::Vector2d u = projection.project(X);
        double tau = 0;
        if (scan) {
          // The line v is scanned at scan_start + (v + 1/2) T / H; first order in the motion since mid:
          // u(tau) = u + tau du, solved for the line it lands on.
          const Eigen::Vector2d du =
              projection.project(X + v + w.cross(X - Xc)) - u;  // affine: the image velocity
          const double line = (u.y() + tau0 * du.y()) / (1 - a * du.y());
          tau = tau0 + a * line;
          u += tau * du;
        }
        const double e = bilinear(f.smoothed, u.x(), u.y()) - ref_values[k];
        const float* L = &rows[6 * k];
        J[0] = L[0], J[1] = L[1], J[3] = L[3], J[4] = L[4], J[5] = L[5];
        const double gu = L[0] / camera.px, gv = L[1] / camera.py;  // grey levels per first-frame pixel
        J[6] = tau * camera.px * (B(0, 0) * gu + B(0, 1) * gv);
        J[7] = tau * camera.py * (B(1, 0) * gu + B(1, 1) * gv);
        for (int i = 0; i < kParams; ++i) {
          (*g)(i) += J[i] * e;
          for (int j = i; j < kParams; ++j) (*H)(i, j) += J[i] * J[j];
        }
        *sse += e * e;
      }
    *H = H->selfadjointView<Eigen::Upper>();
  }

  // Whether the template's corners under pose M lie in the frame (the resampling clamps to the border).
  bool templateInside(const vpHomogeneousMatrix& M) const {
    for (int k = 0; k < 4; ++k) {
      const Eigen::Vector2d u =
          project(M, transform(oMcp, planePoint(rect.x + (k & 1) * (rect.width - 1),
                                                rect.y + (k >> 1) * (rect.height - 1))));
      if (!(u.x() >= 0 && u.y() >= 0 && u.x() <= camera.width - 1.0 && u.y() <= camera.height - 1.0))
        return false;
    }
    return true;
  }

  // The largest move of a template corner between two poses, first-frame pixels.
  double cornerMove(const vpHomogeneousMatrix& P, const vpHomogeneousMatrix& Q) const {
    double worst = 0;
    for (int k = 0; k < 4; ++k) {
      const Eigen::Vector3d X = transform(
          oMcp, planePoint(rect.x + (k & 1) * (rect.width - 1), rect.y + (k >> 1) * (rect.height - 1)));
      worst = std::max(worst, (project(P, X) - project(Q, X)).norm());
    }
    return worst;
  }

  // Gauss-Newton on the parameters `free` from pose *M and *twist; fills the result's iterations, residual,
  // status (kTracked, kNotConverged or kLost on a divergence) and the covariance of the free pose rows.
  template <size_t N>
  void solve(const Frame& f, const std::array<int, N>& free, vpHomogeneousMatrix* M, vpColVector* twist,
             PlanarPoseResult* out) const {
    Matrix8 H;
    Vector8 g;
    double sse = 0;
    Eigen::Matrix<double, N, N> Hf = Eigen::Matrix<double, N, N>::Identity();
    bool converged = false;
    Eigen::Matrix<double, N, 1> previous = Eigen::Matrix<double, N, 1>::Zero();
    for (int it = 0; it < options.max_iterations; ++it) {
      normalEquations(f, *M, *twist, &H, &g, &sse);
      Eigen::Matrix<double, N, 1> gf;
      for (size_t i = 0; i < N; ++i) {
        gf(i) = g(free[i]);
        for (size_t j = 0; j < N; ++j) Hf(i, j) = H(free[i], free[j]);
      }
      Eigen::Matrix<double, N, 1> step = -Hf.ldlt().solve(gf);
      // The first frame's noise inflates J^T J (its gradient is the interaction's), so that each step
      // falls short by the same fraction and the steps shrink geometrically along one direction: jump to
      // the limit of that series (Aitken) when two steps in a row agree in direction.
      const double ratio = previous.norm() > 0 ? step.norm() / previous.norm() : 0.0;
      const bool aligned = previous.norm() > 0 && step.dot(previous) > 0.95 * step.norm() * previous.norm();
      previous = step;
      if (aligned && ratio > 0.2 && ratio < 0.95) step /= 1 - ratio;
      vpHomogeneousMatrix next;
      vpColVector next_twist;
      double move = 0;
      for (int shrink = 0; shrink < 8; ++shrink) {
        vpColVector d(6, 0.0);
        next_twist = *twist;
        for (size_t i = 0; i < N; ++i) (free[i] < 6 ? d[free[i]] : next_twist[free[i] - 6]) += step(i);
        next = *M * oMcp * vpExponentialMap::direct(d) * cpMo;
        // The velocity's share of the step: how far it moves the template's top and bottom lines.
        const double dv = std::hypot(next_twist[0] - (*twist)[0], next_twist[1] - (*twist)[1]) * camera.px *
                          (f.timestamp - f.scan_start) * 0.5 * rect.height / camera.height;
        move = std::max(cornerMove(next, *M), dv);
        if (!(move > options.max_step_px)) break;
        step *= 0.5;  // far from the minimum: a shorter step in the same direction
      }
      ++out->iterations;
      if (!std::isfinite(move) || move > options.max_step_px) {
        out->status = TrackStatus::kLost;
        return;
      }
      *M = next;
      *twist = next_twist;
      if (move < options.convergence_px) {
        converged = true;
        break;
      }
    }
    const long n = static_cast<long>(ref_values.size());
    out->residual_rms = std::sqrt(sse / std::max<long>(n, 1));
    out->status = converged ? TrackStatus::kTracked : TrackStatus::kNotConverged;
    // The noise from the residual. The smoothing correlates neighbouring residuals: white noise through a
    // Gaussian of std s is one independent sample per 4 pi s^2 pixels, so the count is divided by that
    // (still a lower bound: the scan noise is correlated along the lines, and a renderer's or a sample's
    // own misfit is not noise).
    const double area = std::max(1.0, 4 * M_PI * options.smoothing_sigma * options.smoothing_sigma);
    const Eigen::Matrix<double, N, N> C =
        (area * sse / std::max<double>(n - static_cast<long>(N), 1)) * Hf.inverse();
    out->covariance.setZero();
    for (size_t i = 0; i < N; ++i)
      for (size_t j = 0; j < N; ++j)
        if (free[i] < 6 && free[j] < 6) out->covariance(free[i], free[j]) = C(i, j);
  }

  // The motion of the sample is a velocity of the template centre's point and a rotation about it (about
  // the SEM frame's origin, 5 mm away, a rotation rate's error would read as a velocity).
  vpHomogeneousMatrix predict(const vpHomogeneousMatrix& P, const vpColVector& twist, double dt) const {
    if (!(dt > 0)) return P;
    const vpRotationMatrix R(vpThetaUVector(twist[3] * dt, twist[4] * dt, twist[5] * dt));
    vpHomogeneousMatrix M = turnedAbout(P, R, transform(P, oCentre));
    for (int i = 0; i < 3; ++i) M[i][3] += twist[i] * dt;
    return M;
  }
  void setRotationRate(const vpHomogeneousMatrix& from, const vpHomogeneousMatrix& to, double dt,
                       vpColVector* twist) const {
    if (!(dt > 0)) return;
    const vpThetaUVector tu(to.getRotationMatrix() * from.getRotationMatrix().inverse());
    for (int i = 0; i < 3; ++i) (*twist)[3 + i] = tu[i] / dt;
  }

  // Moves the prediction in x, y and rz by what moved the rigid warp: where the prediction puts the
  // template centre and its x direction, against where the template tracker found them.
  vpHomogeneousMatrix alignToRigid(const vpHomogeneousMatrix& predicted, const TemplateWarp& warp) const {
    const double r = 0.25 * (rect.width - 1);
    const Eigen::Vector3d A = transform(oMcp, planePoint(c0.x(), c0.y()));
    const Eigen::Vector3d B = transform(oMcp, planePoint(c0.x() + r, c0.y()));
    const Eigen::Vector2d pa = project(predicted, A), pb = project(predicted, B);
    const double theta_p = std::atan2(pb.y() - pa.y(), pb.x() - pa.x());
    const Eigen::Vector2d found = warp.map(c0, Eigen::Vector2d::Zero());
    const Eigen::Vector2d xa = projection.backProject(pa), xf = projection.backProject(found);
    vpHomogeneousMatrix to_origin, turn, back;
    to_origin[0][3] = -xa.x();
    to_origin[1][3] = -xa.y();
    turn.buildFrom(vpTranslationVector(0, 0, 0), vpRotationMatrix(vpRxyzVector(0, 0, warp.theta - theta_p)));
    back[0][3] = xf.x();
    back[1][3] = xf.y();
    return back * turn * to_origin * predicted;
  }

  void applyDepth(PlanarPoseResult* r) const {
    r->depth_given = depth_given;
    if (!depth_given) return;
    r->cMo[2][3] += depth - transform(r->cMo, oCentre).z();
    r->covariance(2, 2) = depth_std * depth_std;
  }

  // The velocity of the template centre's point at frame `j` from the positions of frames first..last
  // (tracking/positions_velocity.hpp), or nan if too few of them were tracked.
  Eigen::Vector2d positionsVelocity(int j, int first, int last) const {
    first = std::max(first, 0), last = std::min<int>(last, static_cast<int>(track.mids.size()) - 1);
    return options.velocity_per_frame ? stepVelocity(track, j, first, last)
                                      : smoothPathVelocity(track, j, first, last);
  }

  // The final solve of the oldest pending frame, with the positions up to the newest frame.
  void finalizeOldest() {
    Frame& f = pending.front();
    PlanarPoseResult r = f.provisional;
    r.final = true;
    if (r.ok()) {
      const int j = f.index, newest = static_cast<int>(track.mids.size()) - 1;
      const Eigen::Vector2d own(f.twist[0], f.twist[1]);
      // Centred, then one-sided sets of positions; the first whose velocity agrees with the shear's.
      const std::array<std::array<int, 2>, 3> windows = {{{j - 2, j + 2}, {j - 3, j}, {j, j + 3}}};
      bool found = !options.scan_motion;  // without the scan model the velocity does not matter
      Eigen::Vector2d velocity = own;
      for (const auto& win : windows) {
        if (found) break;
        if (win[1] > newest) continue;
        const Eigen::Vector2d v = positionsVelocity(j, win[0], win[1]);
        if (std::isfinite(v.x()) && (v - own).norm() <= options.velocity_step) {
          velocity = v, found = true;
          break;
        }
      }
      vpColVector twist = f.twist;
      vpHomogeneousMatrix M = r.cMo;
      if (found) {
        if (options.scan_motion) twist[0] = velocity.x(), twist[1] = velocity.y();
        const int provisional_iterations = r.iterations;
        if (tilts_seen) solve(f, kFinal, &M, &twist, &r);
        if (!tilts_seen) solve(f, kFinalTiltsHeld, &M, &twist, &r);
        r.iterations += provisional_iterations;
        // The same rule as the provisional result's: a final fit that no longer explains the frame.
        if (r.ok() && residual_level > 0 && r.residual_rms > options.max_residual_ratio * residual_level)
          r.status = TrackStatus::kLost;
      }
      if (r.ok()) {
        // What this frame needs, less what was applied after its prediction.
        correction = tiltBetween(f.provisional.cMo, M) * f.corrected * corrected.inverse();
        corrected = correction * corrected;
        r.cMo = M;
        r.velocity = velocity;
        r.velocity_from_positions = found;
        r.tilts_held = !tilts_seen || !found;
        applyDepth(&r);
      }
    }
    finals.push_back(r);
    spare.push_back(f.smoothed);
    pending.pop_front();
  }
};

PlanarPoseTracker::PlanarPoseTracker(const CameraModel& camera, const PlanarPoseTrackerOptions& options)
    : impl_(std::make_unique<Impl>()) {
  options.validate();
  camera.validate();
  if (camera.kind != CameraModelKind::kParallel)
    throw Error("PlanarPoseTracker: needs a parallel camera (the SEM's); got " + camera.toString());
  impl_->camera = camera;
  impl_->projection = camera.parallel();
  impl_->options = options;
  impl_->rigid = TemplateTracker(options.rigid);
}

PlanarPoseTracker::~PlanarPoseTracker() = default;
PlanarPoseTracker::PlanarPoseTracker(PlanarPoseTracker&&) noexcept = default;
PlanarPoseTracker& PlanarPoseTracker::operator=(PlanarPoseTracker&&) noexcept = default;

const PlanarPoseTrackerOptions& PlanarPoseTracker::options() const {
  return impl_->options;
}
const TemplateTracker& PlanarPoseTracker::rigidTracker() const {
  return impl_->rigid;
}

void PlanarPoseTracker::initialize(const cv::Mat& first, double scan_start, double timestamp,
                                   const cv::Rect& rect, const vpHomogeneousMatrix& cMo) {
  Impl& m = *impl_;
  if (first.type() != CV_8UC1 || first.cols != static_cast<int>(m.camera.width) ||
      first.rows != static_cast<int>(m.camera.height))
    throw Error("PlanarPoseTracker: expected an 8-bit frame of the camera's " +
                std::to_string(m.camera.width) + "x" + std::to_string(m.camera.height) + " px");
  m.rigid.initialize(first, rect);
  m.rect = rect;
  m.c0 = m.rigid.templateCentre();
  if (!std::isfinite(scan_start) || !std::isfinite(timestamp) || timestamp < scan_start)
    throw Error("PlanarPoseTracker::initialize: expected finite scan times, scan_start <= timestamp");
  const DepthPlane at_c = DepthPlane::fromPose(cMo, CameraModelKind::kParallel);  // throws if edge-on
  m.cpMo = translationZ(-at_c.depth(0, 0, CameraModelKind::kParallel)) * cMo;
  m.oMcp = m.cpMo.inverse();
  m.plane = DepthPlane::fromPose(m.cpMo, CameraModelKind::kParallel);
  m.oCentre = transform(m.oMcp, m.planePoint(m.c0.x(), m.c0.y()));
  m.plane_points.resize(static_cast<size_t>(rect.area()));
  for (int r = 0, k = 0; r < rect.height; ++r)
    for (int c = 0; c < rect.width; ++c, ++k) m.plane_points[k] = m.planePoint(rect.x + c, rect.y + r);
  m.tilts_seen = std::acos(std::min(1.0, std::abs(cMo[2][2]))) >= m.options.min_tilt_deg * M_PI / 180;
  first.convertTo(m.reference, CV_32F);
  m.buildFeature();
  m.pending.clear();
  m.finals.clear();
  m.frames = 0;
  m.last_pose = cMo;
  m.residual_level = 0;
  m.corrected = m.correction = vpRotationMatrix();
  m.last_twist = vpColVector(6, 0.0);
  m.last_mid = 0.5 * (scan_start + timestamp);
  m.track.mids = {m.last_mid};
  m.track.starts = {scan_start};
  m.track.positions = {m.centreOf(cMo)};
  m.track.first_at_rest = true;
  m.track.max_acceleration = m.options.max_acceleration;
}

void PlanarPoseTracker::setDepth(double z, double z_std) {
  if (!std::isfinite(z) || !(z_std >= 0))
    throw Error("PlanarPoseTracker::setDepth: expected a finite z, std >= 0");
  impl_->depth_given = true;
  impl_->depth = z;
  impl_->depth_std = z_std;
}

PlanarPoseResult PlanarPoseTracker::track(const cv::Mat& frame, double scan_start, double timestamp) {
  Impl& m = *impl_;
  if (m.rows.empty()) throw Error("PlanarPoseTracker::track: initialize() first");
  if (frame.type() != CV_8UC1 || frame.size() != m.reference.size())
    throw Error("PlanarPoseTracker::track: expected an 8-bit frame of the first frame's size");
  if (!std::isfinite(scan_start) || !std::isfinite(timestamp) || timestamp < scan_start ||
      !(0.5 * (scan_start + timestamp) > m.track.mids.back()))
    throw Error(
        "PlanarPoseTracker::track: expected finite scan times, scan_start <= timestamp, the scan's "
        "middle after the last frame's");
  Impl::Frame f;
  f.index = ++m.frames;
  f.scan_start = scan_start, f.timestamp = timestamp, f.mid = 0.5 * (scan_start + timestamp);
  if (!m.spare.empty()) f.smoothed = m.spare.back(), m.spare.pop_back();
  PlanarPoseResult& r = f.provisional;
  r.frame = f.index;
  r.rigid = m.rigid.track(frame);
  m.smoothFrame(frame, &f.smoothed);

  // The prediction: the last pose moved on at the last velocity, with the last final solve's tilt
  // correction, then moved in x, y, rz as the rigid warp moved. A rigid warp cannot follow the shear of a
  // sample moving during the scan, and the template tracker may call such a frame lost on its residual;
  // its warp still starts the fit, which models the shear.
  const double dt = f.mid - m.last_mid;
  const vpHomogeneousMatrix P = turnedAbout(m.last_pose, m.correction, transform(m.last_pose, m.oCentre));
  m.correction = vpRotationMatrix();
  f.corrected = m.corrected;
  vpHomogeneousMatrix M = m.predict(P, m.last_twist, dt);
  const bool rigid_usable = r.rigid.ok() || r.rigid.status == TrackStatus::kLost;
  if (rigid_usable) M = m.alignToRigid(M, r.rigid.warp);
  f.twist = m.last_twist;
  // The rotation rate from the turn since the last pose. After the reference (at rest), a stage commanded
  // once a frame started turning at the next scan's start, not at the reference's mid: over dt the rate
  // would be read at about half (at 2 deg/s the scan model then put frame 1 17 nm off in x).
  const bool from_rest = m.options.velocity_per_frame && m.last_mid == m.track.mids.front();
  const double rate_dt =
      from_rest ? f.mid - (m.track.starts.size() > 1 ? m.track.starts[1] : f.scan_start) : dt;
  m.setRotationRate(P, M, rate_dt, &f.twist);  // from the rigid start; the velocity is solved
  if (rigid_usable && m.options.scan_motion) m.solve(f, kProvisional, &M, &f.twist, &r);
  if (rigid_usable && !m.options.scan_motion) m.solve(f, kProvisionalNoScan, &M, &f.twist, &r);
  if (!rigid_usable) r.status = r.rigid.status;
  // Lost when the fit's residual is well above the level of the frames converged so far (the first one's,
  // then their running mean): a match on another part of the sample leaves the texture unexplained. Until a
  // frame has set that level, a frame is kept only if the fit converged: on a blank frame or another sample
  // it runs to its last step. (Not on the template tracker's own status: it calls frames of a photograph or
  // of the sparse sample lost that this fit explains to the noise.)
  if (r.ok() && m.residual_level > 0 && r.residual_rms > m.options.max_residual_ratio * m.residual_level)
    r.status = TrackStatus::kLost;
  if (r.ok() && m.residual_level == 0 && r.status != TrackStatus::kTracked) r.status = TrackStatus::kLost;
  if (r.ok() && !m.templateInside(M)) r.status = TrackStatus::kLeftImage;
  if (r.status == TrackStatus::kTracked)
    m.residual_level = m.residual_level > 0 ? 0.9 * m.residual_level + 0.1 * r.residual_rms : r.residual_rms;
  r.cMo = M;
  if (r.ok()) {
    r.velocity = Eigen::Vector2d(f.twist[0], f.twist[1]);
    m.setRotationRate(P, M, rate_dt, &f.twist);
    m.last_pose = M;
    m.last_twist = f.twist;
    m.last_mid = f.mid;
  }
  m.applyDepth(&r);
  m.track.mids.push_back(f.mid);
  m.track.starts.push_back(f.scan_start);
  m.track.positions.push_back(r.ok() ? m.centreOf(M) : Eigen::Vector2d::Constant(NAN));
  const PlanarPoseResult out = r;
  m.pending.push_back(std::move(f));
  while (!m.pending.empty() && m.pending.front().index + m.options.smoother_lag <= m.frames)
    m.finalizeOldest();
  return out;
}

bool PlanarPoseTracker::popFinal(PlanarPoseResult* out) {
  if (impl_->finals.empty()) return false;
  *out = impl_->finals.front();
  impl_->finals.pop_front();
  return true;
}

void PlanarPoseTracker::finish() {
  while (!impl_->pending.empty()) impl_->finalizeOldest();
}

}  // namespace semvs
