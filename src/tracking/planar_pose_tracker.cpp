#include "semvs/tracking/planar_pose_tracker.hpp"

#include "semvs/core/status.hpp"
#include "semvs/features/photometric.hpp"

#include <visp3/core/vpExponentialMap.h>

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>

namespace semvs {

namespace {

// The rows of the feature's 6-DoF twist the images carry under parallel projection: all but vz.
constexpr std::array<int, 5> kSeen = {0, 1, 3, 4, 5};

vpHomogeneousMatrix translationZ(double z) {
  vpHomogeneousMatrix M;
  M[2][3] = z;
  return M;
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

Eigen::Vector3d transform(const vpHomogeneousMatrix& M, const Eigen::Vector3d& X) {
  return {M[0][0] * X.x() + M[0][1] * X.y() + M[0][2] * X.z() + M[0][3],
          M[1][0] * X.x() + M[1][1] * X.y() + M[1][2] * X.z() + M[1][3],
          M[2][0] * X.x() + M[2][1] * X.y() + M[2][2] * X.z() + M[2][3]};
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
  if (!(max_step_px > 0 && max_step_px <= 1000)) bad("max_step_px", "must be in (0, 1000] px");
}

std::string PlanarPoseResult::summary() const {
  const vpTranslationVector t = cMo.getTranslationVector();
  const vpRxyzVector r(cMo.getRotationMatrix());
  std::ostringstream out;
  out << toString(status) << ": x " << t[0] * 1e6 << " um, y " << t[1] * 1e6 << " um, z " << t[2] * 1e6
      << " um, rxyz " << r[0] * 180 / M_PI << ", " << r[1] * 180 / M_PI << ", " << r[2] * 180 / M_PI
      << " deg; " << iterations << " steps, residual " << residual_rms << " grey levels";
  return out.str();
}

struct PlanarPoseTracker::Impl {
  CameraModel camera;
  PlanarPoseTrackerOptions options;
  TemplateTracker rigid;
  cv::Rect rect, ext;  // the template, and the region resampled around it (the smoothing's reach)
  Eigen::Vector2d c0;
  // c*: the first frame's camera; c' is c* moved along its axis to the sample plane at the template
  // centre, the frame whose twist the feature solves (the rotations least coupled to the translations).
  vpHomogeneousMatrix cpMo, oMcp;
  DepthPlane plane;   // the sample plane in c'
  cv::Mat reference;  // CV_32F first frame
  PhotometricReference feature;
  double feature_variance = -1;  // the reference blur the feature was built with (px^2), -1: none yet
  cv::Mat frame_f32, frame_smoothed, warped, blur_tmp, blur_out, ref_blurred;
  vpHomogeneousMatrix cMo;  // the last good pose, at the middle of its scan (t_mid)
  double t_mid = 0;
  vpColVector velocity = vpColVector(6, 0.0);  // twist of the sample in c (m/s, rad/s): cMo(t) = exp cMo
  Eigen::Vector3d oCentre;                     // the sample point under the template centre
  bool depth_given = false;
  double depth = 0, depth_std = 0;

  Eigen::Vector2d project(const vpHomogeneousMatrix& M, const Eigen::Vector3d& X) const {
    return camera.project(transform(M, X));
  }
  // The sample point a first-frame pixel shows, in c'.
  Eigen::Vector3d planePoint(double u, double v) const {
    const Eigen::Vector2d xy = camera.backProject({u, v});
    return {xy.x(), xy.y(), plane.depth(xy.x(), xy.y(), CameraModelKind::kParallel)};
  }

  void buildFeature(double variance) {
    const double total = options.smoothing_sigma * options.smoothing_sigma + std::max(variance, 0.0);
    reference.copyTo(ref_blurred);
    cv::Mat region = ref_blurred(ext);
    blurVariance(reference(ext), total, &blur_tmp, &blur_out);
    blur_out.copyTo(region);
    PhotometricOptions o;
    o.gradient = GradientSource::kDesired;
    o.border = 3;
    o.roi = rect;
    feature = PhotometricReference(ref_blurred, camera, plane, o);
    feature_variance = variance;
  }

  // The frame resampled into the first frame's geometry over ext (bilinear in double: cv::remap rounds
  // positions to 1/32 px, a step the tilts' 0.01 px signal cannot live with; the frame was smoothed before,
  // so that bilinear resampling blurs it alike at every sub-pixel phase) (the rest of `warped` is unused):
  // each line where the sample was, at pose M, when the scan reached it (scan_motion), then smoothed.
  void resample(const vpHomogeneousMatrix& M, double scan_start, double timestamp) {
    const vpHomogeneousMatrix McP = M * oMcp;
    const double T = timestamp - scan_start, H = camera.height, mid = 0.5 * (scan_start + timestamp);
    const bool scan = options.scan_motion && T > 0;
    const Eigen::Vector3d v(velocity[0], velocity[1], velocity[2]), w(velocity[3], velocity[4], velocity[5]);
    for (int r = 0; r < ext.height; ++r) {
      float* out = warped.ptr<float>(ext.y + r) + ext.x;
      for (int c = 0; c < ext.width; ++c) {
        const Eigen::Vector3d X = transform(McP, planePoint(ext.x + c, ext.y + r));
        Eigen::Vector2d u = camera.project(X);
        if (scan) {
          // The line v is scanned at scan_start + (v + 1/2) T / H; first order in the motion since mid:
          // u(tau) = u + tau du, solved for the line it lands on.
          const Eigen::Vector3d Xdot = v + w.cross(X);
          const Eigen::Vector2d du = camera.project(X + Xdot) - u;  // affine: the image velocity
          const double a = T / H, tau0 = scan_start + 0.5 * a - mid;
          const double line = (u.y() + tau0 * du.y()) / (1 - a * du.y());
          u += (tau0 + a * line) * du;
        }
        out[c] = static_cast<float>(bilinear(frame_smoothed, u.x(), u.y()));
      }
    }
  }

  // The frame with the smoothing and, when it is sharper than the template, the relative blur.
  void smoothFrame(const cv::Mat& frame, double variance) {
    frame.convertTo(frame_f32, CV_32F);
    const double total = options.smoothing_sigma * options.smoothing_sigma + std::max(-variance, 0.0);
    blurVariance(frame_f32, total, &blur_tmp, &frame_smoothed);
  }

  // The largest move of a template corner between two poses, first-frame pixels.
  double cornerMove(const vpHomogeneousMatrix& A, const vpHomogeneousMatrix& B) const {
    double worst = 0;
    for (int k = 0; k < 4; ++k) {
      const Eigen::Vector3d X = transform(
          oMcp, planePoint(rect.x + (k & 1) * (rect.width - 1), rect.y + (k >> 1) * (rect.height - 1)));
      worst = std::max(worst, (project(A, X) - project(B, X)).norm());
    }
    return worst;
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
    const Eigen::Vector2d xa = camera.backProject(pa), xf = camera.backProject(found);
    vpHomogeneousMatrix to_origin, turn, back;
    to_origin[0][3] = -xa.x();
    to_origin[1][3] = -xa.y();
    turn.buildFrom(vpTranslationVector(0, 0, 0), vpRotationMatrix(vpRxyzVector(0, 0, warp.theta - theta_p)));
    back[0][3] = xf.x();
    back[1][3] = xf.y();
    return back * turn * to_origin * predicted;
  }

  void applyDepth(vpHomogeneousMatrix* M) const {
    if (!depth_given) return;
    (*M)[2][3] += depth - transform(*M, oCentre).z();
  }
};

PlanarPoseTracker::PlanarPoseTracker(const CameraModel& camera, const PlanarPoseTrackerOptions& options)
    : impl_(std::make_unique<Impl>()) {
  options.validate();
  camera.validate();
  if (camera.kind != CameraModelKind::kParallel)
    throw Error("PlanarPoseTracker: needs a parallel camera (the SEM's); got " + camera.toString());
  impl_->camera = camera;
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
  const int margin =
      3 + static_cast<int>(std::ceil(3 * (m.options.smoothing_sigma + m.options.rigid.max_blur_sigma)));
  m.ext = cv::Rect(rect.x - margin, rect.y - margin, rect.width + 2 * margin, rect.height + 2 * margin) &
          cv::Rect(0, 0, first.cols, first.rows);
  const DepthPlane at_c = DepthPlane::fromPose(cMo, CameraModelKind::kParallel);  // throws if edge-on
  const double axis_depth = at_c.depth(0, 0, CameraModelKind::kParallel);
  m.cpMo = translationZ(-axis_depth) * cMo;
  m.oMcp = m.cpMo.inverse();
  m.plane = DepthPlane::fromPose(m.cpMo, CameraModelKind::kParallel);
  m.oCentre = transform(m.oMcp, m.planePoint(m.c0.x(), m.c0.y()));
  first.convertTo(m.reference, CV_32F);
  m.warped = cv::Mat::zeros(first.size(), CV_32F);
  m.buildFeature(0);
  m.cMo = cMo;
  m.velocity = vpColVector(6, 0.0);
  m.t_mid = 0.5 * (scan_start + timestamp);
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
  if (m.feature.empty()) throw Error("PlanarPoseTracker::track: initialize() first");
  if (frame.type() != CV_8UC1 || frame.size() != m.reference.size())
    throw Error("PlanarPoseTracker::track: expected an 8-bit frame of the first frame's size");
  PlanarPoseResult result;
  result.rigid = m.rigid.track(frame);
  const double v = result.rigid.variance_px2;
  m.smoothFrame(frame, v);
  const double mid = 0.5 * (scan_start + timestamp);
  const double dt = mid - m.t_mid;
  // The prediction: the last pose moved on at the last velocity to this frame's middle.
  vpHomogeneousMatrix M = m.cMo;
  if (dt > 0) M = vpExponentialMap::direct(m.velocity, dt) * m.cMo;
  // A rigid warp cannot follow the shear of a sample moving during the scan, and the template tracker may
  // call such a frame lost on its residual; its warp still starts the 6-DoF fit, which models the shear.
  const bool rigid_usable = result.rigid.ok() || result.rigid.status == TrackStatus::kLost;
  if (rigid_usable) M = m.alignToRigid(M, result.rigid.warp);

  const double rebuild = std::max(m.options.rigid.relinearize_variance, 0.25 * std::abs(m.feature_variance));
  if (std::abs(std::max(v, 0.0) - std::max(m.feature_variance, 0.0)) > rebuild)
    m.buildFeature(std::max(v, 0.0));

  FeatureEquations eq;
  bool converged = false, diverged = false;
  Eigen::Matrix<double, 5, 5> H5 = Eigen::Matrix<double, 5, 5>::Zero();
  // The velocity the scan model uses is the one from the last pose to this frame's: from the rigid start
  // first (the shear of a 20 um/s motion is worth degrees of tilt: unmodelled, the first step diverges),
  // then from the 6-DoF pose, a second pass.
  const int passes = m.options.scan_motion ? 2 : 1;
  const vpColVector last_velocity = m.velocity;  // kept if the frame is lost
  for (int pass = 0; pass < passes && !diverged; ++pass) {
    if (dt > 0) m.velocity = vpExponentialMap::inverse(M * m.cMo.inverse(), dt);
    converged = false;
    for (int it = 0; it < m.options.max_iterations; ++it) {
      m.resample(M, scan_start, timestamp);
      m.feature.accumulate(m.warped, &eq);
      Eigen::Matrix<double, 5, 1> g;
      for (int i = 0; i < 5; ++i) {
        g(i) = eq.Jte(kSeen[i]);
        for (int j = 0; j < 5; ++j) H5(i, j) = eq.JtJ(kSeen[i], kSeen[j]);
      }
      const Eigen::Matrix<double, 5, 1> d5 = -H5.ldlt().solve(g);
      vpColVector d(6, 0.0);
      for (int i = 0; i < 5; ++i) d[kSeen[i]] = d5(i);
      const vpHomogeneousMatrix next = M * m.oMcp * vpExponentialMap::direct(d) * m.cpMo;
      const double step = m.cornerMove(next, M);
      ++result.iterations;
      if (!std::isfinite(step) || step > m.options.max_step_px) {
        diverged = true;
        break;
      }
      M = next;
      if (step < m.options.convergence_px) {
        converged = true;
        break;
      }
    }
  }
  result.residual_rms = eq.rmsError();
  m.applyDepth(&M);
  result.cMo = M;
  result.depth_given = m.depth_given;
  if (diverged || !rigid_usable || !(result.rigid.ok() || converged)) {
    result.status = diverged || rigid_usable ? TrackStatus::kLost : result.rigid.status;
    m.velocity = last_velocity;
    return result;  // the last good pose and velocity stay for the next frame
  }
  result.status = converged ? TrackStatus::kTracked : TrackStatus::kNotConverged;
  // The noise from the residual (the smoothed images' residuals are correlated: this is a lower bound).
  const double dof = std::max<double>(eq.count - 5, 1);
  const Eigen::Matrix<double, 5, 5> C5 = (eq.squared_error / dof) * H5.inverse();
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j) result.covariance(kSeen[i], kSeen[j]) = C5(i, j);
  if (m.depth_given) result.covariance(2, 2) = m.depth_std * m.depth_std;

  if (dt > 0) m.velocity = vpExponentialMap::inverse(M * m.cMo.inverse(), dt);
  m.cMo = M;
  m.t_mid = mid;
  return result;
}

}  // namespace semvs
