// StageBase and MicroscopeBase: what a lab's device does not implement answers kNotSupported (the capability
// query a loop acts on), and devices cannot be copied.
#include "semvs/devices/microscope.hpp"
#include "semvs/devices/stage.hpp"

#include <gtest/gtest.h>

#include <type_traits>

namespace semvs {
namespace {

// The least a lab's stage implements.
class MinimalStage : public StageBase {
 public:
  Status getPose(StagePose* pose) override {
    *pose = {};
    return Status::ok();
  }
  Status stop() override { return Status::ok(); }
  MoveStatus moveStatus() override { return MoveStatus::kStopped; }
  const StageLimits& limits() const override { return limits_; }

 private:
  StageLimits limits_;
};

class MinimalMicroscope : public MicroscopeBase {
 public:
  Status acquire(Frame*) override { return Status::ok(); }
  double workingDistance() const override { return wd_; }
  Status setWorkingDistance(double m) override {
    wd_ = m;
    return Status::ok();
  }
  double magnification() const override { return 1000; }
  int scanSpeed() const override { return 3; }
  double frameTime() const override { return 0.2; }
  double pixelSizeX() const override { return 1e-7; }
  double pixelSizeY() const override { return 1e-7; }
  unsigned width() const override { return 64; }
  unsigned height() const override { return 48; }
  const MicroscopeLimits& limits() const override { return limits_; }

 private:
  double wd_ = 5e-3;
  MicroscopeLimits limits_;
};

TEST(DeviceBase, StageBaseAnswersNotSupportedForWhatTheStageLacks) {
  MinimalStage s;
  EXPECT_TRUE(s.isReferenced());
  EXPECT_EQ(s.reference().code(), StatusCode::kNotSupported);
  EXPECT_EQ(s.move(StagePose{}).code(), StatusCode::kNotSupported);
  vpColVector twist(6, 0.0);
  EXPECT_EQ(s.setVelocity(twist, TwistFrame::kBase).code(), StatusCode::kNotSupported);
  EXPECT_EQ(s.setPivot(Eigen::Vector3d::Zero(), PivotMode::kFixed).code(), StatusCode::kNotSupported);
  EXPECT_EQ(s.setCommandTimeout(0.5).code(), StatusCode::kNotSupported);
  EXPECT_TRUE(std::isinf(s.commandTimeout()));
  EXPECT_EQ(s.pivotMode(), PivotMode::kRelative);
  EXPECT_EQ(s.pivot(), Eigen::Vector3d::Zero());
}

TEST(DeviceBase, StageBaseReachabilityIsTheLimits) {
  MinimalStage s;
  EXPECT_TRUE(s.isPoseReachable({1e-3, 0, 0, 0, 0, 0}));
  EXPECT_FALSE(s.isPoseReachable({7e-3, 0, 0, 0, 0, 0}));  // x within +-6 mm
}

TEST(DeviceBase, MicroscopeBaseAcceptsOnlyItsCurrentMagnificationAndScanSpeed) {
  MinimalMicroscope m;
  EXPECT_TRUE(m.setMagnification(1000).isOk());
  EXPECT_EQ(m.setMagnification(2000).code(), StatusCode::kNotSupported);
  EXPECT_TRUE(m.setScanSpeed(3).isOk());
  EXPECT_EQ(m.setScanSpeed(4).code(), StatusCode::kNotSupported);
}

TEST(DeviceBase, DevicesCannotBeCopied) {
  EXPECT_FALSE(std::is_copy_constructible_v<Stage>);
  EXPECT_FALSE(std::is_copy_assignable_v<Stage>);
  EXPECT_FALSE(std::is_copy_constructible_v<Microscope>);
  EXPECT_FALSE(std::is_copy_assignable_v<Microscope>);
  EXPECT_FALSE(std::is_copy_constructible_v<MinimalStage>);
}

}  // namespace
}  // namespace semvs
