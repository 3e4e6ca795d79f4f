// The template tracker and the partial pose on synthetic images of known warp and blur: the analytic
// derivatives against numeric ones, recovery of (theta, tx, ty, sigma) on a real texture, the sign of the
// blur, the loss detection and the pose from the warp.

#include "semvs/tracking/template_tracker.hpp"
#include "semvs/core/status.hpp"
#include "semvs/tracking/partial_pose.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>
#include <random>

namespace semvs {
namespace {

constexpr double kDeg = M_PI / 180;
const char* kKlimt = "/usr/share/visp-images-data/ViSP-images/Klimt/Klimt.pgm";

cv::Mat loadTexture() {
  cv::Mat image = cv::imread(kKlimt, cv::IMREAD_GRAYSCALE);
  if (image.empty()) throw Error(std::string("cannot read ") + kKlimt);
  cv::Mat f;
  image.convertTo(f, CV_32F);
  return f;
}

cv::Mat blurred(const cv::Mat& image, double sigma) {
  if (sigma <= 0) return image.clone();
  cv::Mat out, tmp;
  blurVariance(image, sigma * sigma, &tmp, &out);
  return out;
}

// The frame a warp w(x) = R (x - c0) + c0 + t of `source` shows: frame(u) = source(w^-1(u)), bicubic.
cv::Mat warped(const cv::Mat& source, const Eigen::Vector2d& c0, const TemplateWarp& w) {
  const double c = std::cos(w.theta) / w.scale, s = std::sin(w.theta) / w.scale;
  // w^-1(u) = R^T (u - c0 - t) / scale + c0
  cv::Mat M = (cv::Mat_<double>(2, 3) << c, s, 0, -s, c, 0);
  const double ux = c0.x() + w.tx, uy = c0.y() + w.ty;
  M.at<double>(0, 2) = c0.x() - (c * ux + s * uy);
  M.at<double>(1, 2) = c0.y() - (-s * ux + c * uy);
  cv::Mat out;
  cv::warpAffine(source, out, M, source.size(), cv::INTER_CUBIC | cv::WARP_INVERSE_MAP, cv::BORDER_REFLECT);
  return out;
}

struct Truth {
  TemplateWarp warp;
  double sigma = 0;
};

// First frame and a frame of known relative blur: the texture pre-blurred (so that bicubic resampling is
// exact to well under the tolerances), the blurrier of the two blurred further by |sigma|.
void makePair(const Truth& truth, cv::Mat* first, cv::Mat* frame, const cv::Rect& rect) {
  static const cv::Mat texture = loadTexture();
  const cv::Mat base = blurred(texture, 1.0);
  const Eigen::Vector2d c0(rect.x + 0.5 * (rect.width - 1), rect.y + 0.5 * (rect.height - 1));
  const double extra = std::fabs(truth.sigma);
  *first = truth.sigma < 0 ? blurred(base, extra) : base.clone();
  *frame = warped(base, c0, truth.warp);
  if (truth.sigma > 0) *frame = blurred(*frame, extra);
}

const cv::Rect kRect(200, 150, 256, 256);

TEST(TemplateTrackerOptions, ValidateNamesTheBadField) {
  TemplateTrackerOptions o;
  EXPECT_NO_THROW(o.validate());
  o.pyramid_levels = 0;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("pyramid_levels"), std::string::npos);
  o = {};
  o.max_residual_ratio = 0.5;
  EXPECT_NE(test::errorOf([&] { o.validate(); }).find("max_residual_ratio"), std::string::npos);
  o = {};
  o.min_visible_fraction = 0;
  EXPECT_NE(test::errorOf([&] { TemplateTracker t(o); }).find("min_visible_fraction"), std::string::npos);
}

// ||A - B|| / ||B||. The analytic columns differentiate the continuous image (interpolated central
// differences); a bilinear interpolant's slope is constant across a pixel, so the numeric steps span half a
// pixel of image motion (the rotation's at the template's corner) and the image is smooth.
double normError(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return (a - b).norm() / b.norm();
}

// The residual's analytic Jacobian against central differences, both blur sides and at zero blur.
TEST(TemplateResidual, AnalyticJacobianMatchesNumericDerivatives) {
  const cv::Mat first = blurred(loadTexture(), 2.5);
  const Eigen::Vector2d c0(kRect.x + 127.5, kRect.y + 127.5);
  const cv::Mat frame = warped(first, c0, {1.5 * kDeg, 2.3, -1.2, 1});
  const cv::Rect rect(260, 210, 96, 96);
  for (double sigma : {1.6, -1.4, 0.0}) {
    SCOPED_TRACE("sigma " + std::to_string(sigma));
    const Eigen::Vector4d at(1.2 * kDeg, 2.0, -1.0, sigma);
    auto f = [&](const Eigen::VectorXd& q) {
      Eigen::VectorXd r;
      templateResidual(first, rect, frame, {q(0), q(1), q(2), 1}, q(3), &r);
      return r;
    };
    Eigen::VectorXd r;
    Eigen::MatrixXd J;
    templateResidual(first, rect, frame, {at(0), at(1), at(2), 1}, at(3), &r, &J);
    const Eigen::MatrixXd Jn = test::numericJacobian(f, at, Eigen::Vector4d(0.5 / 68, 0.5, 0.5, 0.02));
    // Measured: theta 0.040 .. 0.050, tx, ty 0.020 .. 0.028, sigma 0.026; a wrong sign, a factor 2 (sigma
    // for sigma^2) or a missing factor sigma gives 0.5 or more.
    for (int k = 0; k < 3; ++k) EXPECT_LT(normError(J.col(k), Jn.col(k)), 0.08) << "column " << k;
    if (sigma != 0)
      EXPECT_LT(normError(J.col(3), Jn.col(3)), 0.08);
    else
      EXPECT_LT(Jn.col(3).cwiseAbs().maxCoeff(),
                1e-2 * J.col(1).cwiseAbs().maxCoeff());  // dI/dsigma = 0 at 0
  }
}

TrackResult trackPair(const Truth& truth, const TemplateTrackerOptions& options = {}) {
  cv::Mat first, frame;
  makePair(truth, &first, &frame, kRect);
  TemplateTracker tracker(options);
  tracker.initialize(first, kRect);
  return tracker.track(frame);
}

TEST(TemplateTracker, RecoversAKnownWarpAndABlurrierFrame) {
  for (const Truth& truth : {Truth{{2.0 * kDeg, 3.4, -2.1, 1}, 2.0}, Truth{{-4.0 * kDeg, -7.7, 5.3, 1}, 1.0},
                             Truth{{0.5 * kDeg, 0.25, 0.6, 1}, 3.0}}) {
    const TrackResult r = trackPair(truth);
    SCOPED_TRACE(r.summary());
    std::printf(
        "truth theta %.3f deg t (%.3f, %.3f) sigma %.2f: errors %.4f deg, (%.4f, %.4f) px, sigma %.4f px\n",
        truth.warp.theta / kDeg, truth.warp.tx, truth.warp.ty, truth.sigma,
        (r.warp.theta - truth.warp.theta) / kDeg, r.warp.tx - truth.warp.tx, r.warp.ty - truth.warp.ty,
        r.sigma_px - truth.sigma);
    EXPECT_TRUE(r.ok());
    EXPECT_NEAR(r.warp.tx, truth.warp.tx, 0.05);
    EXPECT_NEAR(r.warp.ty, truth.warp.ty, 0.05);
    EXPECT_NEAR(r.warp.theta / kDeg, truth.warp.theta / kDeg, 0.01);
    EXPECT_NEAR(r.sigma_px, truth.sigma, 0.1);
    EXPECT_GT(r.sigma_px, 0);
  }
}

TEST(TemplateTracker, AFrameSharperThanTheTemplateGivesANegativeSigma) {
  for (const Truth& truth :
       {Truth{{1.0 * kDeg, -2.6, 1.9, 1}, -2.0}, Truth{{-1.5 * kDeg, 4.1, 0.3, 1}, -1.2}}) {
    const TrackResult r = trackPair(truth);
    SCOPED_TRACE(r.summary());
    std::printf(
        "truth theta %.3f deg t (%.3f, %.3f) sigma %.2f: errors %.4f deg, (%.4f, %.4f) px, sigma %.4f px\n",
        truth.warp.theta / kDeg, truth.warp.tx, truth.warp.ty, truth.sigma,
        (r.warp.theta - truth.warp.theta) / kDeg, r.warp.tx - truth.warp.tx, r.warp.ty - truth.warp.ty,
        r.sigma_px - truth.sigma);
    EXPECT_TRUE(r.ok());
    EXPECT_NEAR(r.warp.tx, truth.warp.tx, 0.05);
    EXPECT_NEAR(r.warp.ty, truth.warp.ty, 0.05);
    EXPECT_NEAR(r.warp.theta / kDeg, truth.warp.theta / kDeg, 0.01);
    EXPECT_NEAR(r.sigma_px, truth.sigma, 0.1);
    EXPECT_LT(r.sigma_px, 0);
  }
}

TEST(TemplateTracker, WithoutTheBlurParameterADefocusedFrameLeavesThreeTimesTheResidual) {
  // The blur model is what absorbs the defocus: without it the residual is several times larger.
  const Truth truth{{1.0 * kDeg, 1.5, -0.5, 1}, 2.5};
  TemplateTrackerOptions plain;
  plain.estimate_blur = false;
  const TrackResult with = trackPair(truth), without = trackPair(truth, plain);
  EXPECT_GT(without.residual_rms, 3 * with.residual_rms) << with.summary() << " / " << without.summary();
}

TEST(TemplateTracker, RecoversScaleWhenAsked) {
  TemplateTrackerOptions o;
  o.estimate_scale = true;
  const Truth truth{{1.0 * kDeg, 2.2, -1.7, 1.03}, 1.5};
  const TrackResult r = trackPair(truth, o);
  SCOPED_TRACE(r.summary());
  EXPECT_TRUE(r.ok());
  EXPECT_NEAR(r.warp.scale, 1.03, 1e-3);
  EXPECT_NEAR(r.warp.tx, truth.warp.tx, 0.05);
  EXPECT_NEAR(r.sigma_px, truth.sigma, 0.1);
}

TEST(TemplateTracker, CovarianceMatchesTheScatterOverNoiseRealisations) {
  // White noise, no blur: the covariance from the residuals' noise should predict the scatter of tx.
  const Truth truth{{0.5 * kDeg, 1.3, -0.8, 1}, 0};
  cv::Mat first, frame;
  makePair(truth, &first, &frame, kRect);
  std::mt19937 rng(7);
  std::normal_distribution<float> noise(0, 4);
  auto noisy = [&](const cv::Mat& m) {
    cv::Mat out = m.clone();
    for (int y = 0; y < out.rows; ++y)
      for (int x = 0; x < out.cols; ++x) out.at<float>(y, x) += noise(rng);
    return out;
  };
  TemplateTrackerOptions o;
  o.robust = TrackerLoss::kNone;
  o.estimate_blur = false;
  TemplateTracker tracker(o);
  tracker.initialize(first, kRect);
  double sum = 0, sum2 = 0, predicted = 0;
  const int runs = 30;
  for (int k = 0; k < runs; ++k) {
    tracker.reset({});
    const TrackResult r = tracker.track(noisy(frame));
    sum += r.warp.tx;
    sum2 += r.warp.tx * r.warp.tx;
    predicted += r.covariance(TrackResult::kTx, TrackResult::kTx);
  }
  const double mean = sum / runs, scatter = std::sqrt(sum2 / runs - mean * mean);
  const double std_predicted = std::sqrt(predicted / runs);
  EXPECT_GT(std_predicted, 0.5 * scatter);
  EXPECT_LT(std_predicted, 2.0 * scatter);
  EXPECT_NEAR(mean, truth.warp.tx, 0.05);
}

TEST(TemplateTracker, AnotherImageIsLost) {
  cv::Mat first, frame;
  makePair({}, &first, &frame, kRect);
  cv::Mat other;
  cv::flip(frame, other, -1);  // the same grey levels, another place
  TemplateTracker tracker;
  tracker.initialize(first, kRect);
  const TrackResult r = tracker.track(other);
  EXPECT_FALSE(r.ok()) << r.summary();
  EXPECT_LT(r.confidence, 0.2);
}

TEST(TemplateTracker, ATemplateOutsideTheFrameHasLeftTheImage) {
  cv::Mat first, frame;
  const Truth truth{{0, 0, 0, 1}, 0};
  makePair(truth, &first, &frame, kRect);
  TemplateTracker tracker;
  tracker.initialize(first, kRect);
  tracker.reset({0, -kRect.x - 200.0, 0, 1});  // the template's centre 72 px left of the frame
  const TrackResult r = tracker.track(frame);
  EXPECT_EQ(r.status, TrackStatus::kLeftImage) << r.summary();
}

TEST(TemplateTracker, AnUntexturedTemplateIsDegenerate) {
  cv::Mat stripes(480, 640, CV_32F);
  for (int y = 0; y < stripes.rows; ++y)
    for (int x = 0; x < stripes.cols; ++x) stripes.at<float>(y, x) = 128 + 60 * std::sin(0.3 * x);
  TemplateTracker tracker;
  tracker.initialize(stripes, kRect);
  const TrackResult r = tracker.track(stripes);  // nothing tells ty
  EXPECT_EQ(r.status, TrackStatus::kDegenerate) << r.summary();
}

TEST(TemplateTracker, RefusesATemplateOutsideTheImageAndAFrameOfAnotherSize) {
  cv::Mat image(100, 100, CV_8U, cv::Scalar(0));
  TemplateTracker tracker;
  EXPECT_NE(
      test::errorOf([&] { tracker.initialize(image, cv::Rect(90, 10, 20, 20)); }).find("inside the image"),
      std::string::npos);
  tracker.initialize(image, cv::Rect(30, 30, 32, 32));
  cv::Mat other(101, 100, CV_8U, cv::Scalar(0));
  EXPECT_NE(test::errorOf([&] { tracker.track(other); }).find("size or type"), std::string::npos);
}

// Partial pose: a sample pose seen through the camera, its warp, and back.
TEST(PartialPose, RecoversThePoseAWarpShowsAndCarriesItsCovariance) {
  ParallelProjection camera(8.97e6, 8.99e6, 511.5, 383.5, Distortion{2e-9, 1e-4, 0, 0});
  const Eigen::Vector2d c0(400.5, 300.5), size(128, 128);
  const PartialPose reference{2e-6, -1e-6, 3.0};
  PartialPoseEstimator estimator(camera, c0, size, reference);
  // Truth: the sample moved to (X, Y, theta); the warp that fits the projected grid.
  const double X = 7.5e-6, Y = 4.25e-6, theta_deg = 9.0;
  const auto& object = estimator.objectPoints();
  const auto& grid = estimator.templatePoints();
  auto project = [&](int i) {
    const double t = theta_deg * kDeg, c = std::cos(t), s = std::sin(t);
    const Eigen::Vector2d o = object[i];
    return camera.project(Eigen::Vector3d(c * o.x() - s * o.y() + X, s * o.x() + c * o.y() + Y, 1));
  };
  // The warp from two grid points (the distortion makes it approximate: the fit must still find the pose).
  const int centre = static_cast<int>(grid.size()) / 2;
  const Eigen::Vector2d uc = project(centre), ur = project(centre + 1);
  const Eigen::Vector2d dir = ur - uc;
  TemplateWarp warp{std::atan2(dir.y(), dir.x()), uc.x() - c0.x(), uc.y() - c0.y(), 1};
  Eigen::Matrix<double, 5, 5> cov = Eigen::Matrix<double, 5, 5>::Zero();
  cov(1, 1) = cov(2, 2) = 0.01;  // 0.1 px std on tx, ty, none on theta
  const PartialPose pose = estimator.estimate(warp, cov);
  SCOPED_TRACE(pose.summary());
  EXPECT_TRUE(pose.converged);
  // The rigid warp cannot follow px != py and the distortion exactly (fit rms 0.014 px): the pose is held
  // to 0.05 px of image motion, i.e. 5.6 nm, and 0.05 px at the grid's 64 px radius, 0.045 deg.
  EXPECT_LT(pose.rms_px, 0.05);
  EXPECT_NEAR(pose.X, X, 0.05 / 8.97e6);
  EXPECT_NEAR(pose.Y, Y, 0.05 / 8.99e6);
  EXPECT_NEAR(pose.theta_z_deg, theta_deg, 0.05 / 64 / kDeg);
  // A pure translation of the image moves X by tx / px: var X = var tx / px^2 (plus the fit's residual).
  EXPECT_NEAR(std::sqrt(pose.covariance(0, 0)), 0.1 / 8.97e6, 0.15 * 0.1 / 8.97e6);
  EXPECT_NEAR(std::sqrt(pose.covariance(1, 1)), 0.1 / 8.99e6, 0.15 * 0.1 / 8.99e6);

  // Without distortion the model is exact: the fit's residual vanishes and the pose is exact.
  ParallelProjection ideal(8.97e6, 8.97e6, 511.5, 383.5);
  PartialPoseEstimator exact(ideal, c0, size);
  const TemplateWarp w2{4 * kDeg, 12.5, -3.25, 1};
  const PartialPose p2 = exact.estimate(w2, cov);
  const Eigen::Vector2d centre_object = ideal.backProject(c0);
  const double c = std::cos(w2.theta), s = std::sin(w2.theta);
  const Eigen::Vector2d moved = ideal.backProject(c0 + Eigen::Vector2d(w2.tx, w2.ty));
  EXPECT_NEAR(p2.X, moved.x() - (c * centre_object.x() - s * centre_object.y()), 1e-12);
  EXPECT_NEAR(p2.Y, moved.y() - (s * centre_object.x() + c * centre_object.y()), 1e-12);
  EXPECT_NEAR(p2.theta_z_deg, 4, 1e-9);
  EXPECT_LT(p2.rms_px, 1e-6);
}

}  // namespace
}  // namespace semvs
