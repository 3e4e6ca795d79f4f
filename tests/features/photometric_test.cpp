// The photometric feature: perspective rows against ViSP 3.5's vpFeatureLuminance on the same image, the
// fused normal equations against the explicit N x 6 matrix, the parallel rows against a finite-difference
// image motion, and the options' checks.
#include "semvs/features/photometric.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "semvs/features/photometric_feature.hpp"
#include "test_support.hpp"

#include <visp3/core/vpExponentialMap.h>
#include <visp3/visual_features/vpFeatureLuminance.h>

#include <opencv2/imgproc.hpp>

#include <gtest/gtest.h>

#include <cstdio>
#include <random>

namespace semvs {
namespace {

// A band-limited random texture with structure at several scales, 0..255.
cv::Mat texture(int w, int h, unsigned seed, double finest_sigma = 1.2) {
  cv::RNG rng(seed);
  cv::Mat acc = cv::Mat::zeros(h, w, CV_32F);
  for (double s = finest_sigma; s < 20; s *= 2) {
    cv::Mat n(h, w, CV_32F);
    rng.fill(n, cv::RNG::NORMAL, 0, 1);
    cv::GaussianBlur(n, n, cv::Size(0, 0), s);
    acc += n * (s / finest_sigma);
  }
  cv::normalize(acc, acc, 20, 235, cv::NORM_MINMAX);
  return acc;
}

// The library's camera model for an image: the given kind and intrinsics, the image's size.
CameraModel cameraFor(const cv::Mat& image, CameraModelKind kind, double px, double py, double u0,
                      double v0) {
  return {kind, px, py, u0, v0, {}, static_cast<unsigned>(image.cols), static_cast<unsigned>(image.rows)};
}
constexpr CameraModelKind kParallel = CameraModelKind::kParallel;
constexpr CameraModelKind kPerspective = CameraModelKind::kPerspective;

cv::Mat toU8(const cv::Mat& f) {
  cv::Mat u;
  f.convertTo(u, CV_8U);
  return u;
}

TEST(PhotometricFeature, PerspectiveRowsEqualViSPLuminance) {
  const cv::Mat img = toU8(texture(160, 120, 3));
  vpImage<unsigned char> I(img.rows, img.cols);
  for (int i = 0; i < img.rows; ++i)
    for (int j = 0; j < img.cols; ++j) I[i][j] = img.at<unsigned char>(i, j);
  vpCameraParameters cam(870, 860, 81.5, 58.25);
  const double Z = 0.6;

  vpFeatureLuminance s;
  s.init(I.getHeight(), I.getWidth(), Z);
  s.setCameraParameters(cam);
  s.buildFrom(I);
  vpMatrix Lv;
  s.interaction(Lv);

  PhotometricOptions o;
  o.border = 10;
  PhotometricReference ref(img, cameraFor(img, kPerspective, 870, 860, 81.5, 58.25),
                           DepthPlane::constant(Z, kPerspective), o);
  vpMatrix L;
  vpColVector e;
  ref.interaction(img, &L, &e);
  ASSERT_EQ(L.getRows(), Lv.getRows());
  ASSERT_EQ(L.getCols(), 6u);
  double max_diff = 0, max_abs = 0;
  for (unsigned r = 0; r < L.getRows(); ++r)
    for (unsigned c = 0; c < 6; ++c) {
      max_diff = std::max(max_diff, std::abs(L[r][c] - Lv[r][c]));
      max_abs = std::max(max_abs, std::abs(Lv[r][c]));
    }
  EXPECT_GT(max_abs, 0);
  EXPECT_LE(max_diff / max_abs, 1e-9);
  // The feature values are the same pixels in the same order: e = I - I = 0 and ViSP's s is I.
  EXPECT_EQ(e.frobeniusNorm(), 0.0);
}

TEST(PhotometricFeature, FusedNormalEquationsMatchExplicitMatrix) {
  const cv::Mat des = texture(200, 150, 5);
  cv::Mat cur;
  const cv::Mat shift = (cv::Mat_<double>(2, 3) << 1, 0.01, 1.3, -0.01, 1, -0.7);
  cv::warpAffine(des, cur, shift, des.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  const cv::Mat cur8 = toU8(cur);
  // A tilted plane (parallel model): Z affine in x, y.
  vpHomogeneousMatrix cMs(2e-6, -1e-6, 5e-3, vpMath::rad(4), vpMath::rad(-3), vpMath::rad(10));
  for (auto model : {kParallel, kPerspective}) {
    for (auto src : {GradientSource::kDesired, GradientSource::kCurrent, GradientSource::kMean}) {
      for (int masked = 0; masked < 4; ++masked) {
        const double smooth = masked & 1 ? 1.5 : 0.0;
        PhotometricOptions o;
        o.gradient = src;
        o.smoothing_sigma = smooth;
        o.roi = cv::Rect(5, 8, 170, 120);
        if (masked & 2) {
          o.mask = cv::Mat(des.size(), CV_8U, cv::Scalar(1));
          o.mask(cv::Rect(40, 40, 30, 20)).setTo(0);
        }
        cv::Mat d8 = toU8(des);
        const CameraModel cam = model == kParallel ? cameraFor(d8, model, 8.97e6, 8.95e6, 99.5, 74.5)
                                                   : cameraFor(d8, model, 900, 905, 99.5, 74.5);
        PhotometricReference ref(d8, cam, DepthPlane::fromPose(cMs, model), o);
        PhotometricNormalEquations eq;
        ref.accumulate(cur8, &eq);
        vpMatrix L;
        vpColVector e;
        ref.interaction(cur8, &L, &e);
        Eigen::MatrixXd Le(L.getRows(), 6);
        Eigen::VectorXd ee(e.getRows());
        for (unsigned r = 0; r < L.getRows(); ++r) {
          for (unsigned c = 0; c < 6; ++c) Le(r, c) = L[r][c];
          ee(r) = e[r];
        }
        ASSERT_EQ(eq.count, static_cast<long>(L.getRows()));
        // The fused path stores gradients in single precision and sums rows in single precision on the
        // unmasked fast path: about 1e-6 relative.
        const Eigen::MatrixXd H = Le.transpose() * Le, g = Le.transpose() * ee;
        SCOPED_TRACE(testing::Message() << "model " << int(model) << " source " << int(src) << " smooth "
                                        << smooth << " mask " << (masked & 2));
        EXPECT_LT(test::relativeError(eq.JtJ, H), 2e-6);
        EXPECT_LT(test::relativeError(eq.Jte, g), 2e-6);
        EXPECT_NEAR(eq.squared_error, ee.squaredNorm(), 1e-6 * ee.squaredNorm());
      }
    }
  }
}

TEST(PhotometricFeature, ParallelRowsPredictTheImageChangeOfASampleMotion) {
  // Render a texture on a tilted plane under parallel projection, move the sample by a small twist u (at c's
  // origin, in c), and compare I(t) - I(0) with -L u dt: the rows' convention and the depth plane together.
  const int W = 240, H = 180;
  const double px = 8.97e6, u0 = (W - 1) / 2.0, v0 = (H - 1) / 2.0;
  // An analytic texture (a sum of plane waves of 0.1 .. 0.3 rad per image pixel), evaluated exactly: no
  // interpolation error competes with the 0.1 px motions.
  struct Wave {
    double kx, ky, phase, amp;
  };
  std::vector<Wave> waves;
  std::mt19937 gen(4);
  std::uniform_real_distribution<double> uk(0.1 * px, 0.3 * px), ua(0, 2 * kPi);
  for (int k = 0; k < 12; ++k) {
    const double kk = uk(gen), dir = ua(gen);
    waves.push_back({kk * std::cos(dir), kk * std::sin(dir), ua(gen), 8.0});
  }
  auto render = [&](const vpHomogeneousMatrix& cMs) {
    // For each pixel, intersect the viewing line (x, y, Z) with the plane and evaluate the texture there.
    const vpHomogeneousMatrix sMc = cMs.inverse();
    const DepthPlane p = DepthPlane::fromPose(cMs, kParallel);
    cv::Mat out(H, W, CV_32F);
    for (int i = 0; i < H; ++i)
      for (int j = 0; j < W; ++j) {
        const double x = (j - u0) / px, y = (i - v0) / px, Z = p.depth(x, y, kParallel);
        const vpColVector sX = sMc * vpColVector({x, y, Z, 1});
        double v = 128;
        for (const Wave& w : waves) v += w.amp * std::cos(w.kx * sX[0] + w.ky * sX[1] + w.phase);
        out.at<float>(i, j) = static_cast<float>(v);
      }
    return out;
  };
  const vpHomogeneousMatrix cMs(0, 0, 5e-3, vpMath::rad(5), 0, 0);
  const cv::Mat I0 = render(cMs);
  PhotometricOptions o;
  o.gradient = GradientSource::kDesired;
  PhotometricReference ref(I0, cameraFor(I0, kParallel, px, px, u0, v0), DepthPlane::fromPose(cMs, kParallel),
                           o);
  const double dt = 1;
  // Small motions: 0.1 px translations, 0.05 px rotations at the field's edge (about c's origin).
  const double lin = 0.1 / px, ang_z = 0.05 / (W / 2.0), ang_xy = lin / 5e-3;
  for (int k = 0; k < 6; ++k) {
    vpColVector u(6, 0.0);
    u[k] = k < 3 ? lin : (k == 5 ? ang_z : ang_xy);
    if (k == 2) continue;  // vz: no image change under parallel projection (beyond defocus, not rendered)
    // The sample moves by u for dt: cMs(dt) = exp(u dt) cMs.
    vpColVector v6(6);
    for (int i = 0; i < 6; ++i) v6[i] = u[i] * dt;
    const vpHomogeneousMatrix D = vpExponentialMap::direct(v6, 1.0);
    const cv::Mat I1 = render(D * cMs);
    vpMatrix L;
    vpColVector e;
    ref.interaction(I1, &L, &e);
    const vpColVector predicted = -(L * u) * dt;
    double num = 0, den = 0;
    for (unsigned r = 0; r < e.getRows(); ++r) {
      num += (e[r] - predicted[r]) * (e[r] - predicted[r]);
      den += e[r] * e[r];
    }
    SCOPED_TRACE(k);
    EXPECT_GT(den, 0);
    EXPECT_LT(std::sqrt(num / den), 0.1);  // first order: the rest is the second-order term and the filter
  }
}

// The parallel pass with the current or the mean gradient runs a vectorized row without a mask and the
// per-pixel loop with one: with a mask that keeps every pixel both give the same normal equations, to
// the reordering of double sums.
// The unmasked rows against the masked per-pixel loop in double (a mask of ones takes that loop). The
// desired gradient's rows sum in double: equal to 1e-12. The current and mean gradients' rows (the coarse
// rungs) sum each row in eight float lanes (AVX2): a lane's sum of about w / 8 terms is within
// (w / 8 + 8) 2^-24 of the sum of their magnitudes, 8e-7 at this width and 4e-6 at a level-1 servo frame's
// 492 columns. Desired and current differ (other seeds), so J^T e is far from zero and 1e-5 of each norm
// holds that bound with margin; a lost tap, pixel or term moves them by 1e-3 or more. Widths of 183 and
// 492 columns leave a tail of 7 and 4 pixels after the vectors.
TEST(PhotometricFeature, UnmaskedRowsMatchThePerPixelLoopDoubleToTheDigitFloatWithinTheirBound) {
  for (int cols : {203, 512}) {
    const int rows = cols * 3 / 4;
    const cv::Mat desired = texture(cols, rows, 11), current = texture(cols, rows, 12);
    const CameraModel cam = cameraFor(desired, kParallel, 8.97e6, 8.9e6, 0.5 * cols, 0.49 * rows);
    const DepthPlane plane{1e-3, 0.08, -0.03};
    for (GradientSource src : {GradientSource::kCurrent, GradientSource::kMean, GradientSource::kDesired}) {
      PhotometricOptions plain;
      plain.gradient = src;
      plain.smoothing_sigma = 1.0;
      PhotometricOptions masked = plain;
      masked.mask = cv::Mat(desired.size(), CV_8UC1, cv::Scalar(255));
      PhotometricNormalEquations a, b;
      PhotometricReference(desired, cam, plane, plain).accumulate(current, &a);
      PhotometricReference(desired, cam, plane, masked).accumulate(current, &b);
      SCOPED_TRACE(std::to_string(cols) + " columns, gradient source " +
                   std::to_string(static_cast<int>(src)));
      const double tol = src == GradientSource::kDesired ? 1e-12 : 1e-5;
      const double dJtJ = (a.JtJ - b.JtJ).norm() / b.JtJ.norm(), dJte = (a.Jte - b.Jte).norm() / b.Jte.norm();
      const double dee = std::abs(a.squared_error - b.squared_error) / b.squared_error;
      std::printf("%d columns, source %d: |dJtJ| %.2e, |dJte| %.2e, |dee| %.2e (relative; bound %.0e)\n",
                  cols, static_cast<int>(src), dJtJ, dJte, dee, tol);
      EXPECT_EQ(a.count, b.count);
      EXPECT_LE(dJtJ, tol);
      EXPECT_LE(dJte, tol);
      EXPECT_LE(dee, tol);
    }
  }
}

// Where the float rows' sums would overflow (the gradient in grey levels per metre squared beyond 3e38:
// here a pixel scale of 1e18 per metre), the rows are summed in double instead: J^T J finite and equal to
// the per-pixel loop's (before, it came out NaN).
TEST(PhotometricFeature, UnmaskedRowsWhoseFloatSumsWouldOverflowAreSummedInDouble) {
  const cv::Mat desired = texture(203, 151, 11), current = texture(203, 151, 12);
  const CameraModel cam = cameraFor(desired, kParallel, 1e18, 1e18, 101.5, 75.5);
  for (GradientSource src : {GradientSource::kCurrent, GradientSource::kMean}) {
    PhotometricOptions plain;
    plain.gradient = src;
    PhotometricOptions masked = plain;
    masked.mask = cv::Mat(desired.size(), CV_8UC1, cv::Scalar(255));
    PhotometricNormalEquations a, b;
    PhotometricReference(desired, cam, DepthPlane{1e-3, 0, 0}, plain).accumulate(current, &a);
    PhotometricReference(desired, cam, DepthPlane{1e-3, 0, 0}, masked).accumulate(current, &b);
    SCOPED_TRACE(static_cast<int>(src));
    ASSERT_TRUE(a.JtJ.allFinite());
    ASSERT_TRUE(a.Jte.allFinite());
    EXPECT_LE((a.JtJ - b.JtJ).norm(), 1e-12 * b.JtJ.norm());
    EXPECT_LE((a.Jte - b.Jte).norm(), 1e-12 * b.Jte.norm());
  }
}

// The 16-bit pass (sixteen_bit_desired) against the float pass on the same frame: J^T J the same, J^T e and
// e^T e within the bound sixteenBitBound() derives from the quantization steps and the float rounding of
// both passes, on a 1024x768 servo-sized image whose desired values are not 1/128 steps (so that both the
// image's and the gradients' rounding enter) and on a mean of 8 byte frames (exact in 1/128 steps).
TEST(PhotometricFeature, SixteenBitDesiredPassIsWithinItsDerivedBoundOfTheFloatPass) {
  const cv::Mat textured = texture(1024, 768, 21);
  cv::Mat mean8 = cv::Mat::zeros(textured.size(), CV_32F);
  cv::RNG rng(22);
  for (int k = 0; k < 8; ++k) {
    cv::Mat noise(textured.size(), CV_32F), frame;
    rng.fill(noise, cv::RNG::NORMAL, 0, 6);
    toU8(textured + noise).convertTo(frame, CV_32F);
    mean8 += frame;
  }
  mean8 /= 8;
  const CameraModel cam = cameraFor(textured, kParallel, 8.97e6, 8.95e6, 511.5, 383.5);
  const DepthPlane plane = DepthPlane::fromPose(
      vpHomogeneousMatrix(1e-6, -2e-6, 5e-3, vpMath::rad(5), vpMath::rad(-3), vpMath::rad(10)), kParallel);
  for (int exact = 0; exact < 2; ++exact) {
    SCOPED_TRACE(exact ? "mean of 8 byte frames" : "float texture");
    const cv::Mat& desired = exact ? mean8 : textured;
    // The frame: the texture moved by a fraction of a pixel, with scan noise, in bytes.
    cv::Mat moved, noise(desired.size(), CV_32F);
    const cv::Mat shift = (cv::Mat_<double>(2, 3) << 1, 0.002, 0.7, -0.002, 1, -0.4);
    cv::warpAffine(textured, moved, shift, desired.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
    rng.fill(noise, cv::RNG::NORMAL, 0, 8);
    const cv::Mat frame = toU8(moved + noise);
    PhotometricOptions o;
    const PhotometricReference plain(desired, cam, plane, o);
    o.sixteen_bit_desired = true;
    const PhotometricReference sixteen(desired, cam, plane, o);
    ASSERT_FALSE(plain.sixteenBit());
    ASSERT_TRUE(sixteen.sixteenBit());
    PhotometricNormalEquations a, b;
    plain.accumulate(frame, &a);
    sixteen.accumulate(frame, &b);
    Eigen::Matrix<double, 6, 1> bound_Jte;
    double bound_ee = 0;
    sixteen.sixteenBitBound(frame, &bound_Jte, &bound_ee);
    EXPECT_EQ(a.count, b.count);
    EXPECT_EQ(a.JtJ, b.JtJ);
    for (int k = 0; k < 6; ++k) {
      SCOPED_TRACE(k);
      EXPECT_LE(std::abs(b.Jte(k) - a.Jte(k)), bound_Jte(k));
      // The bound is of the order of the float rounding, not of J^T e itself.
      EXPECT_LT(bound_Jte(k), 1e-3 * a.Jte.cwiseAbs().maxCoeff());
    }
    EXPECT_LE(std::abs(b.squared_error - a.squared_error), bound_ee);
    EXPECT_LT(bound_ee, 1e-3 * a.squared_error);
    std::printf("%s: |d J^T e| / |J^T e| %.2e (bound %.2e), |d e^T e| / e^T e %.2e (bound %.2e)\n",
                exact ? "mean of 8 byte frames" : "float texture", (b.Jte - a.Jte).norm() / a.Jte.norm(),
                bound_Jte.norm() / a.Jte.norm(),
                std::abs(b.squared_error - a.squared_error) / a.squared_error, bound_ee / a.squared_error);
  }
}

// A desired image outside the 16-bit range, a mask or another gradient keep the float pass.
TEST(PhotometricFeature, SixteenBitDesiredPassOnlyWhereItApplies) {
  cv::Mat des = texture(200, 150, 23);
  const CameraModel cam = cameraFor(des, kParallel, 8.97e6, 8.95e6, 99.5, 74.5);
  PhotometricOptions o;
  o.sixteen_bit_desired = true;
  EXPECT_TRUE(PhotometricReference(des, cam, DepthPlane::constant(5e-3, kParallel), o).sixteenBit());
  PhotometricOptions mean = o;
  mean.gradient = GradientSource::kMean;
  EXPECT_FALSE(PhotometricReference(des, cam, DepthPlane::constant(5e-3, kParallel), mean).sixteenBit());
  PhotometricOptions masked = o;
  masked.mask = cv::Mat(des.size(), CV_8U, cv::Scalar(1));
  EXPECT_FALSE(PhotometricReference(des, cam, DepthPlane::constant(5e-3, kParallel), masked).sixteenBit());
  des.at<float>(75, 100) = 256;  // above 32767 / 128
  EXPECT_FALSE(PhotometricReference(des, cam, DepthPlane::constant(5e-3, kParallel), o).sixteenBit());
  des.at<float>(75, 100) = -0.5f;
  EXPECT_FALSE(PhotometricReference(des, cam, DepthPlane::constant(5e-3, kParallel), o).sixteenBit());
}

TEST(PhotometricFeature, DepthPlaneOfAPose) {
  const vpHomogeneousMatrix cMs(1e-6, 2e-6, 5e-3, vpMath::rad(5), vpMath::rad(-2), vpMath::rad(30));
  const DepthPlane p = DepthPlane::fromPose(cMs, kParallel);
  // A point of the plane: sX = (a, b, 0) -> cX; its (x, y) must give its Z.
  const vpColVector sX({20e-6, -13e-6, 0, 1});
  const vpColVector cX = cMs * sX;
  EXPECT_NEAR(p.depth(cX[0], cX[1], kParallel), cX[2], 1e-15);
  const DepthPlane q = DepthPlane::fromPose(cMs, kPerspective);
  EXPECT_NEAR(q.depth(cX[0] / cX[2], cX[1] / cX[2], kPerspective), cX[2], 1e-15);
}

TEST(PhotometricFeature, OptionsAreChecked) {
  PhotometricOptions o;
  o.border = 2;
  EXPECT_THROW(o.validate(), Error);
  o.border = 10;
  o.smoothing_sigma = -1;
  EXPECT_THROW(o.validate(), Error);
  o.smoothing_sigma = 0;
  const cv::Mat small = toU8(texture(18, 18, 1));
  EXPECT_THROW(PhotometricReference(small, cameraFor(small, kParallel, 1, 1, 0, 0), DepthPlane{}, o),
               Error);  // smaller than 2 borders
  const cv::Mat img = toU8(texture(40, 30, 1));
  const CameraModel cam = cameraFor(img, kParallel, 1, 1, 0, 0);
  PhotometricReference ref(img, cam, DepthPlane{}, o);
  PhotometricNormalEquations eq;
  EXPECT_THROW(ref.accumulate(small, &eq), Error);  // size differs from the desired image's
  o.mask = cv::Mat(10, 10, CV_8U, cv::Scalar(1));
  EXPECT_THROW(PhotometricReference(img, cam, DepthPlane{}, o), Error);  // mask of another size
}

// The pyramid feature on a rung is the reference of that level applied to the frame's pyrDown levels, and
// its J^T e is half the derivative of e^T e along a camera displacement: a frame shifted by the image motion
// of a displacement +-h in x (parallel model: the image moves by -px h) changes e^T e by 2 (J^T e)_x h.
TEST(PhotometricFeature, PyramidFeatureNormalEquationsMatchTheLevelAndTheNumericDerivative) {
  const cv::Mat des = texture(400, 300, 7, 8.0);
  const CameraModel cam = cameraFor(des, kParallel, 8.97e6, 8.95e6, 199.5, 149.5);
  const DepthPlane plane = DepthPlane::constant(5e-3, kParallel);
  PhotometricPyramidFeature feature(des, des, cam, plane, {{1, 0.0, GradientSource::kCurrent}});
  auto shifted = [&](double du) {
    cv::Mat out;
    const cv::Mat A = (cv::Mat_<double>(2, 3) << 1, 0, du, 0, 1, 0.4);
    cv::warpAffine(des, out, A, des.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
    return out;
  };
  const double du0 = 1.2;  // pixels of level 0: the current frame
  const cv::Mat cur = shifted(du0);
  FeatureEquations eq;
  feature.compute(cur, +1, 0, &eq);
  // The level's own reference on the level's images (binned as cv::pyrDown bins, within float rounding:
  // photometric_filters_test).
  PhotometricOptions o;
  o.gradient = GradientSource::kCurrent;
  o.border = 5;
  cv::Mat d1, c1;
  PyramidDownsampler down;
  down.apply(des, &d1);
  down.apply(cur, &c1);
  PhotometricReference ref(d1, cam.atLevel(1), plane, o);
  FeatureEquations direct;
  ref.accumulate(c1, &direct);
  EXPECT_EQ(eq.count, direct.count);
  EXPECT_LT(test::relativeError(eq.JtJ, direct.JtJ), 1e-12);
  EXPECT_LT(test::relativeError(eq.Jte, direct.Jte), 1e-12);
  EXPECT_DOUBLE_EQ(eq.noise, eq.rmsError());
  // Numeric derivative along d_x (metres): the frame moves by -px d_x.
  const double h = 0.05 / cam.px;
  FeatureEquations ep, em;
  feature.compute(shifted(du0 - cam.px * h), +1, 0, &ep);
  feature.compute(shifted(du0 + cam.px * h), +1, 0, &em);
  const double numeric = (ep.squared_error - em.squared_error) / (2 * h);
  // The 7-tap derivative filter is a smoothed derivative: on this texture (structure from 4 px of the level
  // up) it is within 0.4 %; on finer textures it reads lower (0.72 with 1 px structure).
  EXPECT_NEAR(numeric, 2 * eq.Jte(0), 0.01 * std::abs(2 * eq.Jte(0)));
}

}  // namespace
}  // namespace semvs
