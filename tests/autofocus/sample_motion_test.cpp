// The sample motion of --motion: each key once, every number finite and physical when parsed, and a motion
// the stage cannot follow (speed, acceleration, stroke, a period under two frames) refused before it runs.
#include "semvs/devices/sample_motion.hpp"

#include "semvs/core/status.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

namespace semvs {
namespace {

TEST(SampleMotion, KeyGivenTwiceIsRefusedNamingIt) {
  for (const std::string spec :
       {"sine:axis=z,max_speed=1e-6,axis=x", "sine:max_speed=1e-6,period=20,period=10",
        "rotate:axis=x,speed_deg=0.2,pivot=0;0;0,pivot=1;0;0"}) {
    const std::string e = test::errorOf([&] { parseSampleMotion(spec); });
    EXPECT_NE(e.find("' is given twice"), std::string::npos) << spec << ": " << e;
  }
}

TEST(SampleMotion, NonFiniteAndUnphysicalNumbersAreRefusedWithTheirBounds) {
  const struct {
    std::string spec, must_contain;
  } cases[] = {
      {"sine:max_speed=inf", "max_speed = 'inf': expected a finite number in [-1, 1] m/s"},
      {"sine:max_speed=-nan", "max_speed = '-nan'"},
      {"sine:max_speed=2", "max_speed = '2': expected a finite number in [-1, 1] m/s"},
      {"sine:max_speed=1e-6,period=0", "period = '0': expected a finite number in [0.001, 1e+06] s"},
      {"sine:max_speed=1e-6,period=1e7", "period = '1e7'"},
      {"rotate:speed_deg=1e4", "speed_deg = '1e4': expected a finite number in [-360, 360] deg/s"},
      {"rotate:speed_deg=1,pivot=0;2;0", "pivot = '2': expected a finite number in [-1, 1] m"},
  };
  for (const auto& c : cases) {
    const std::string e = test::errorOf([&] { parseSampleMotion(c.spec); });
    EXPECT_NE(e.find(c.must_contain), std::string::npos) << c.spec << ": " << e;
  }
  // A spec of a megabyte is echoed cut.
  const std::string e =
      test::errorOf([&] { parseSampleMotion("sine:max_speed=" + std::string(1 << 20, '9')); });
  EXPECT_LT(e.size(), 300u);
}

TEST(SampleMotion, CheckHoldsTheMotionToTheStageLimits) {
  const StageLimits limits;  // 1e-3 m/s, 10 deg/s, 1e-2 m/s^2, 6 mm of z travel
  const double frame = 0.22;
  EXPECT_TRUE(parseSampleMotion("sine:axis=z,max_speed=40e-6,period=20").check(limits, frame));
  EXPECT_TRUE(parseSampleMotion("rotate:axis=x,speed_deg=0.2,pivot=0;2e-3;0").check(limits, frame));
  const struct {
    std::string spec, must_contain;
  } refused[] = {
      {"sine:axis=z,max_speed=2e-3,period=20", "max_speed 0.002 m/s exceeds the stage's 0.001 m/s"},
      {"sine:axis=z,max_speed=1e-3,period=0.5", "peak acceleration"},
      {"sine:axis=z,max_speed=1e-3,period=100", "stroke max_speed period / pi = 0.0318"},
      {"sine:axis=z,max_speed=1e-6,period=0.3", "period 0.3 s is shorter than two frames"},
      {"rotate:axis=z,speed_deg=-11", "speed_deg 11 deg/s exceeds the stage's"},
  };
  for (const auto& c : refused) {
    const Status st = parseSampleMotion(c.spec).check(limits, frame);
    EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << c.spec;
    EXPECT_NE(st.message().find(c.must_contain), std::string::npos) << c.spec << ": " << st.message();
  }
}

}  // namespace
}  // namespace semvs
