// PhotometricCamera from the library's CameraModel, and on the levels of the cv::pyrDown pyramid the
// photometric feature measures its coarse rungs on.
#include "semvs/camera/camera_model.hpp"
#include "semvs/core/status.hpp"
#include "semvs/features/photometric.hpp"

#include <gtest/gtest.h>

namespace semvs {
namespace {

const CameraModel kModel{CameraModelKind::kParallel, 8.97e6, 8.95e6, 511.5, 383.5, {}, 1024, 768};

TEST(PhotometricCamera, FromModelTakesItsIntrinsics) {
  const PhotometricCamera c = PhotometricCamera::from(kModel);
  EXPECT_EQ(c.px, kModel.px);
  EXPECT_EQ(c.py, kModel.py);
  EXPECT_EQ(c.u0, kModel.u0);
  EXPECT_EQ(c.v0, kModel.v0);
}

TEST(PhotometricCamera, FromModelRefusesAnInvalidModel) {
  CameraModel m = kModel;
  m.py = -1;
  EXPECT_THROW(PhotometricCamera::from(m), Error);
}

// CameraModel::atLevel is checked against cv::pyrDown (tests/camera/camera_model_test.cpp); the feature's
// camera must put the principal point where it does on every rung.
TEST(PhotometricCamera, AtLevelMatchesCameraModelOnPyrDownLevels) {
  const PhotometricCamera c = PhotometricCamera::from(kModel);
  for (int L = 0; L <= 3; ++L) {
    const PhotometricCamera a = c.atLevel(L), b = PhotometricCamera::from(kModel.atLevel(L));
    EXPECT_DOUBLE_EQ(a.px, b.px) << "level " << L;
    EXPECT_DOUBLE_EQ(a.py, b.py) << "level " << L;
    EXPECT_NEAR(a.u0, b.u0, 1e-12) << "level " << L;
    EXPECT_NEAR(a.v0, b.v0, 1e-12) << "level " << L;
  }
}

}  // namespace
}  // namespace semvs
