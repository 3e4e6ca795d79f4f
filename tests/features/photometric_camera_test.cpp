// The photometric feature takes the library's one camera model: its kind chooses the rows, and a camera
// that is invalid, of another image size or (for the servo's pyramid feature) not parallel is refused.
#include "semvs/camera/camera_model.hpp"
#include "semvs/core/status.hpp"
#include "semvs/features/photometric.hpp"
#include "semvs/features/photometric_feature.hpp"

#include <visp3/core/vpColVector.h>
#include <visp3/core/vpMatrix.h>

#include <opencv2/core.hpp>

#include "test_support.hpp"

#include <gtest/gtest.h>

#include <string>

namespace semvs {
namespace {

cv::Mat noiseImage(int w, int h) {
  cv::Mat img(h, w, CV_8U);
  cv::RNG(3).fill(img, cv::RNG::UNIFORM, 0, 256);
  return img;
}

CameraModel camera(CameraModelKind kind, unsigned w, unsigned h) {
  return {
      kind, kind == CameraModelKind::kParallel ? 8.97e6 : 900.0, 8.95e6, (w - 1) / 2.0, (h - 1) / 2.0, {}, w,
      h};
}

TEST(PhotometricCamera, ACameraOfAnotherImageSizeIsRefusedNamingBothSizes) {
  const cv::Mat img = noiseImage(64, 48);
  const std::string m = test::errorOf([&] {
    PhotometricReference(img, camera(CameraModelKind::kParallel, 1024, 768), DepthPlane{},
                         PhotometricOptions{});
  });
  EXPECT_NE(m.find("1024x768"), std::string::npos) << m;
  EXPECT_NE(m.find("64x48"), std::string::npos) << m;
}

TEST(PhotometricCamera, AnInvalidCameraIsRefused) {
  const cv::Mat img = noiseImage(64, 48);
  CameraModel c = camera(CameraModelKind::kParallel, 64, 48);
  c.py = -1;
  EXPECT_THROW(PhotometricReference(img, c, DepthPlane{}, PhotometricOptions{}), Error);
}

// Parallel rows have no column for a motion along the optical axis (L = [Ix, Iy, 0, ...]); perspective rows
// do (ViSP's vpFeatureLuminance), so the camera's kind alone must switch them.
TEST(PhotometricCamera, TheCameraKindChoosesParallelOrPerspectiveRows) {
  const cv::Mat img = noiseImage(64, 48);
  vpMatrix L;
  vpColVector e;
  const double Z = 5e-3;
  PhotometricReference(img, camera(CameraModelKind::kParallel, 64, 48),
                       DepthPlane::constant(Z, CameraModelKind::kParallel), PhotometricOptions{})
      .interaction(img, &L, &e);
  EXPECT_EQ(L.getCol(2).frobeniusNorm(), 0.0);
  PhotometricReference(img, camera(CameraModelKind::kPerspective, 64, 48),
                       DepthPlane::constant(Z, CameraModelKind::kPerspective), PhotometricOptions{})
      .interaction(img, &L, &e);
  EXPECT_GT(L.getCol(2).frobeniusNorm(), 0.0);
}

TEST(PhotometricCamera, ThePyramidFeatureRefusesAPerspectiveCamera) {
  cv::Mat img;
  noiseImage(64, 48).convertTo(img, CV_32F);
  const std::string m = test::errorOf([&] {
    PhotometricPyramidFeature(img, img, camera(CameraModelKind::kPerspective, 64, 48), DepthPlane{},
                              {{0, 0.0, GradientSource::kDesired}});
  });
  EXPECT_NE(m.find("parallel"), std::string::npos) << m;
}

// The coarse rungs use CameraModel::atLevel, whose size halves as cv::pyrDown's does: an odd-sized frame's
// level-1 reference is accepted with the level-1 camera.
TEST(PhotometricCamera, ThePyramidFeatureAcceptsAnOddSizedFrameOnItsCoarseRung) {
  cv::Mat img;
  noiseImage(65, 49).convertTo(img, CV_32F);
  EXPECT_NO_THROW(PhotometricPyramidFeature(img, img, camera(CameraModelKind::kParallel, 65, 49),
                                            DepthPlane{}, {{1, 0.0, GradientSource::kDesired}}));
}

}  // namespace
}  // namespace semvs
