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

TEST(SampleMotion, RampsAndSumsAddTheirTwists) {
  const SampleMotion m =
      parseSampleMotion("ramp:axis=x,speed=20e-6+rotate:axis=z,speed_deg=2+ramp:axis=rz,speed=-0.5");
  ASSERT_EQ(m.terms.size(), 3u);
  EXPECT_EQ(m.terms[0].kind, MotionTerm::Kind::kRamp);
  const vpColVector w = m.twistAt(7.0);
  EXPECT_DOUBLE_EQ(w[0], 20e-6);
  EXPECT_EQ(w[1], 0.0);
  EXPECT_NEAR(w[5], deg2rad(2 - 0.5), 1e-15);
  // toString reads back as the same motion, and a '+' inside a number is the number's.
  EXPECT_EQ(parseSampleMotion(m.toString()).toString(), m.toString());
  const SampleMotion e = parseSampleMotion("sine:axis=y,max_speed=1e+0,period=2e+1+ramp:axis=z,speed=-1e-6");
  ASSERT_EQ(e.terms.size(), 2u);
  EXPECT_EQ(e.terms[0].max_speed, 1.0);
  EXPECT_EQ(e.terms[0].period, 20.0);
  EXPECT_NEAR(e.twistAt(5.0)[1], 1.0, 1e-12);
  EXPECT_EQ(e.twistAt(5.0)[2], -1e-6);
}

TEST(SampleMotion, BadRampsAndSumsAreRefusedNamingWhy) {
  const struct {
    std::string spec, must_contain;
  } cases[] = {
      {"ramp:axis=rx,speed=1", "axis = 'rx': expected x, y, z or rz"},
      {"ramp:axis=x", "missing speed"},
      {"ramp:speed=1e-6", "missing axis in ramp"},
      {"ramp:axis=x,speed=2", "speed = '2': expected a finite number in [-1, 1] m/s"},
      {"ramp:axis=rz,speed=400", "speed = '400': expected a finite number in [-360, 360] deg/s"},
      {"ramp:axis=x,speed=1e-6+", "speed = '1e-6+'"},  // a '+' before no term is the number's
      {"ramp:axis=x,speed=1e-6+wobble:axis=z", "'wobble': expected none, sine:..., rotate:... or ramp:..."},
      {"rotate:speed_deg=1,pivot=0;0;0+rotate:axis=x,speed_deg=1,pivot=0;0;1", "a sum holds one pivot"},
  };
  for (const auto& c : cases) {
    const std::string e = test::errorOf([&] { parseSampleMotion(c.spec); });
    EXPECT_NE(e.find(c.must_contain), std::string::npos) << c.spec << ": " << e;
  }
}

TEST(SampleMotion, CheckHoldsRampsAndSumsToTheStageLimits) {
  const StageLimits limits;  // 1e-3 m/s, 10 deg/s
  EXPECT_TRUE(parseSampleMotion("ramp:axis=x,speed=20e-6+ramp:axis=y,speed=20e-6").check(limits, 0.22, 110));
  const struct {
    std::string spec;
    double duration;
    std::string must_contain;
  } refused[] = {
      {"ramp:axis=x,speed=2e-3", 0, "ramp speed 0.002 m/s exceeds the stage's 0.001 m/s"},
      {"ramp:axis=rz,speed=12", 0, "ramp speed 12 deg/s exceeds"},
      {"ramp:axis=x,speed=0.8e-3+sine:axis=y,max_speed=0.5e-3,period=20", 0, "peak speeds summed"},
      {"ramp:axis=rz,speed=6+rotate:axis=x,speed_deg=6", 0, "angular speeds summed"},
      {"ramp:axis=z,speed=1e-4", 100,
       "the ramp along z covers 0.01 m in 100 s, more than the stage's travel"},
      {"ramp:axis=rz,speed=1", 31, "covers 31 deg in 31 s, more than the stage's travel of 30 deg"},
  };
  for (const auto& c : refused) {
    const Status st = parseSampleMotion(c.spec).check(limits, 0.22, c.duration);
    EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << c.spec;
    EXPECT_NE(st.message().find(c.must_contain), std::string::npos) << c.spec << ": " << st.message();
  }
  // Without a duration the travel is not checked.
  EXPECT_TRUE(parseSampleMotion("ramp:axis=z,speed=1e-4").check(limits, 0.22));
}

// From the stage's pose when the motion starts: the terms' extremes over the run, summed per axis, within
// the limits (the default scene's stage starts at rz = 4 deg; rz's range is +-15 deg).
TEST(SampleMotion, CheckFromTheStartingPoseKeepsEveryAxisWithinTheLimitsOverTheRun) {
  const StageLimits limits;
  const StagePose start{12e-6, -8e-6, 30e-6, 1.5, -1.0, 4.0};
  const struct {
    std::string spec;
    double duration;
    std::string must_contain;  // "" when accepted
  } cases[] = {
      {"ramp:axis=rz,speed=5", 5.5,
       "the motion takes rz from 4 to 31.5 deg within 5.5 s, beyond the stage's range [-15, 15]"},
      {"ramp:axis=rz,speed=-2", 5.5, ""},  // down to -7 deg
      {"ramp:axis=rz,speed=4+ramp:axis=rz,speed=4", 4.4, "rz from 4 to 39.2"},
      {"rotate:axis=z,speed_deg=9", 4.4, "rz from 4 to 43.6"},
      {"ramp:axis=x,speed=1e-3", 6.6, "x from 1.2e-05 to 0.006612"},
      {"sine:axis=z,max_speed=-1e-4,period=150", 100, "z from 3e-05 to -0.00474"},
      {"ramp:axis=rz,speed=1", 5.5, ""},
      {"sine:axis=z,max_speed=1e-5,period=20", 100, ""},
  };
  for (const auto& c : cases) {
    const Status st = parseSampleMotion(c.spec).check(limits, 0.22, c.duration, &start);
    if (c.must_contain.empty()) {
      EXPECT_TRUE(st.isOk()) << c.spec << ": " << st.message();
      continue;
    }
    EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << c.spec;
    EXPECT_NE(st.message().find(c.must_contain), std::string::npos) << c.spec << ": " << st.message();
  }
}

}  // namespace
}  // namespace semvs
