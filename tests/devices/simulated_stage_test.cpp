// The simulated SmarPod against its specified numbers (docs/stage.md): limits and reachability, saturation,
// the boundary stop, faults, the trapezoidal profile, pivot kinematics, resolution, referencing and
// determinism.

#include "semvs/devices/sim/simulated_stage.hpp"
#include "semvs/devices/sim/simulation.hpp"

#include <gtest/gtest.h>
#include <visp3/core/vpExponentialMap.h>

#include <opencv2/core.hpp>

#include <cmath>
#include <limits>
#include <memory>

namespace semvs {
namespace {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

// The kinematics tests hold one velocity command for seconds: the watchdog is off unless a test asks for it.
SimulatedStageOptions withWatchdog(SimulatedStageOptions o, bool watchdog) {
  if (!watchdog) o.command_timeout = std::numeric_limits<double>::infinity();
  return o;
}

struct Fixture {
  std::shared_ptr<SimulatedClock> clock = std::make_shared<SimulatedClock>(0.0);
  std::unique_ptr<SimulatedStage> stage;
  explicit Fixture(SimulatedStageOptions o = {}, bool watchdog = false)
      : stage(std::make_unique<SimulatedStage>(clock, withWatchdog(o, watchdog))) {}
};

vpColVector twist(double vx, double vy, double vz, double wx, double wy, double wz) {
  vpColVector t(6);
  t[0] = vx, t[1] = vy, t[2] = vz, t[3] = wx, t[4] = wy, t[5] = wz;
  return t;
}

Mat3 rot(const vpHomogeneousMatrix& M) {
  return toEigen(M).topLeftCorner<3, 3>();
}
Vec3 trans(const vpHomogeneousMatrix& M) {
  return toEigen(M).topRightCorner<3, 1>();
}
Vec3 apply(const vpHomogeneousMatrix& M, const Vec3& X) {
  return rot(M) * X + trans(M);
}
double rotationAngle(const Mat3& R) {
  return Eigen::AngleAxisd(R).angle();
}

// exp of a rotation vector, independent of the implementation under test.
Mat3 expRot(const Vec3& phi) {
  const double th = phi.norm();
  if (th == 0) return Mat3::Identity();
  return Eigen::AngleAxisd(th, phi / th).toRotationMatrix();
}

// An angle in degrees as the stage commands it: quantized to 1 urad.
double onGridDeg(double deg) {
  return rad2deg(std::round(deg2rad(deg) / 1e-6) * 1e-6);
}

void expectSamePose(const StagePose& a, const StagePose& b, double lin_tol, double deg_tol) {
  EXPECT_NEAR(a.x, b.x, lin_tol);
  EXPECT_NEAR(a.y, b.y, lin_tol);
  EXPECT_NEAR(a.z, b.z, lin_tol);
  EXPECT_NEAR(a.rx_deg, b.rx_deg, deg_tol);
  EXPECT_NEAR(a.ry_deg, b.ry_deg, deg_tol);
  EXPECT_NEAR(a.rz_deg, b.rz_deg, deg_tol);
}

// Rotation entries and translations (metres) compared separately: after a thousand substeps the rotation
// matrices of two equivalent integrations differ by accumulated rounding (~1e-16 per substep).
void expectSameMotion(const vpHomogeneousMatrix& A, const vpHomogeneousMatrix& B, double lin_tol,
                      double rot_tol) {
  const Eigen::Matrix4d D = toEigen(A) - toEigen(B);
  const double lin = D.topRightCorner<3, 1>().cwiseAbs().maxCoeff();
  const double ang = D.topLeftCorner<3, 3>().cwiseAbs().maxCoeff();
  EXPECT_LE(lin, lin_tol);
  EXPECT_LE(ang, rot_tol);
}

void expectSameMatrix(const vpHomogeneousMatrix& A, const vpHomogeneousMatrix& B, double tol) {
  EXPECT_LE((toEigen(A) - toEigen(B)).cwiseAbs().maxCoeff(), tol);
}

// ---------------------------------------------------------------------------------------------------
// Limits and reachability

TEST(SimulatedStage, MoveOutsideLimitsIsRefusedAndNothingMoves) {
  SimulatedStageOptions o;
  o.initial_pose = {1e-3, -2e-3, 0.5e-3, 1, -2, 3};
  Fixture f(o);
  StagePose before;
  ASSERT_TRUE(f.stage->getPose(&before));
  const vpHomogeneousMatrix M0 = f.stage->platformPoseAt(f.clock->now());
  const StagePose outside[] = {{6.001e-3, 0, 0, 0, 0, 0},  {0, -6.001e-3, 0, 0, 0, 0},
                               {0, 0, 3.0001e-3, 0, 0, 0}, {0, 0, 0, 8.01, 0, 0},
                               {0, 0, 0, 0, -8.01, 0},     {0, 0, 0, 0, 0, 15.01},
                               {NAN, 0, 0, 0, 0, 0}};
  int n = 0;
  for (const StagePose& target : outside) {
    EXPECT_FALSE(f.stage->isPoseReachable(target)) << target.toString();
    for (bool wait : {true, false}) {
      const double t0 = f.clock->now();
      const Status st = f.stage->move(target, {wait, 0});
      EXPECT_EQ(st.code(), StatusCode::kPoseUnreachable) << target.toString() << ": " << st.toString();
      EXPECT_FALSE(st.message().empty());
      EXPECT_EQ(f.clock->now(), t0);  // refused before anything happens, even when asked to wait
      EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kStopped);
      ++n;
    }
  }
  f.clock->advance(1.0);
  StagePose after;
  ASSERT_TRUE(f.stage->getPose(&after));
  EXPECT_EQ(after.toArray(), before.toArray());
  expectSameMatrix(f.stage->platformPoseAt(f.clock->now()), M0, 0.0);
  EXPECT_EQ(f.stage->limitInterventions(), n);
  // The limits themselves are reachable.
  EXPECT_TRUE(f.stage->isPoseReachable({6e-3, -6e-3, 3e-3, 8, -8, 15}));
  EXPECT_TRUE(f.stage->move({6e-3, -6e-3, 3e-3, 8, -8, 15}));
  StagePose corner;
  ASSERT_TRUE(f.stage->getPose(&corner));
  expectSamePose(corner, {6e-3, -6e-3, 3e-3, 8, -8, 15}, 0.5e-9, rad2deg(0.5e-6));
}

TEST(SimulatedStage, FarPivotCannotCarryThePlatformBeyondItsTravel) {
  // Pivot 50 mm above the platform: a tilt of 8 deg about it swings the platform by 50 mm * sin(8 deg)
  // = 7 mm sideways, beyond the 6 mm travel, although the pose in the pivot's chart is inside the limits.
  SimulatedStageOptions o;
  o.pivot = {0, 0, 50e-3};
  Fixture f(o);
  const StagePose tilt{0, 0, 0, 8, 0, 0};
  EXPECT_TRUE(f.stage->limits().contains(tilt));
  EXPECT_FALSE(f.stage->isPoseReachable(tilt));
  EXPECT_EQ(f.stage->move(tilt).code(), StatusCode::kPoseUnreachable);
  EXPECT_TRUE(f.stage->isPoseReachable({0, 0, 0, 4, 0, 0}));  // 3.5 mm: inside
}

// ---------------------------------------------------------------------------------------------------
// Velocity control: saturation, boundary

TEST(SimulatedStage, VelocityCommandsSaturateKeepingDirection) {
  Fixture f;
  const StageLimits& l = f.stage->limits();
  const Vec3 v(3e-3, -4e-3, 1e-3), w(0.3, 0.05, -0.4);
  vpColVector applied;
  ASSERT_TRUE(
      f.stage->setVelocity(twist(v.x(), v.y(), v.z(), w.x(), w.y(), w.z()), TwistFrame::kBase, &applied));
  ASSERT_EQ(applied.size(), 6u);
  const Vec3 va(applied[0], applied[1], applied[2]), wa(applied[3], applied[4], applied[5]);
  EXPECT_NEAR(va.norm(), l.max_linear_speed, 1e-15 * l.max_linear_speed);
  EXPECT_NEAR(wa.norm(), l.max_angular_speed, 1e-15 * l.max_angular_speed);
  EXPECT_LT((va.normalized() - v.normalized()).norm(), 1e-15);
  EXPECT_LT((wa.normalized() - w.normalized()).norm(), 1e-15);
  EXPECT_EQ(f.stage->limitInterventions(), 1);

  // The motion follows the applied twist once the ramp is over: the pivot (the origin) moves at va.
  f.clock->advance(0.5);
  const vpHomogeneousMatrix M1 = f.stage->platformPoseAt(f.clock->now());
  f.clock->advance(0.01);
  const vpHomogeneousMatrix M2 = f.stage->platformPoseAt(f.clock->now());
  EXPECT_LT(((trans(M2) - trans(M1)) / 0.01 - va).norm(), 1e-12);
  EXPECT_NEAR(rotationAngle(rot(M2) * rot(M1).transpose()) / 0.01, l.max_angular_speed, 1e-9);

  // Below the limits the twist is applied as is and not counted.
  ASSERT_TRUE(f.stage->setVelocity(twist(1e-4, 0, 0, 0, 0, 0.01), TwistFrame::kPlatform, &applied));
  EXPECT_EQ(applied[0], 1e-4);
  EXPECT_EQ(applied[5], 0.01);
  EXPECT_EQ(f.stage->limitInterventions(), 1);
  EXPECT_EQ(f.stage->setVelocity(twist(NAN, 0, 0, 0, 0, 0), TwistFrame::kBase).code(),
            StatusCode::kInvalidArgument);
}

TEST(SimulatedStage, AccelerationRampReachesTheCommandInTheAnalyticTime) {
  Fixture f;
  const StageLimits& l = f.stage->limits();
  const double v = 0.8e-3, ta = v / l.max_linear_acceleration;  // 0.08 s
  ASSERT_TRUE(f.stage->setVelocity(twist(v, 0, 0, 0, 0, 0), TwistFrame::kBase));
  // x(t) = a t^2 / 2 during the ramp, then v (t - ta / 2).
  f.clock->advance(0.05);
  EXPECT_NEAR(trans(f.stage->platformPoseAt(f.clock->now())).x(),
              0.5 * l.max_linear_acceleration * 0.05 * 0.05, 1e-15);
  f.clock->advance(0.95);
  EXPECT_NEAR(trans(f.stage->platformPoseAt(f.clock->now())).x(), v * (1.0 - ta / 2), 1e-15);
}

TEST(SimulatedStage, VelocityTowardsABoundaryStopsAtTheBoundary) {
  SimulatedStageOptions o;
  o.initial_pose = {5.9e-3, 0, 0, 0, 0, 14.5};
  Fixture f(o);
  const StageLimits& l = f.stage->limits();
  ASSERT_TRUE(f.stage->setVelocity(twist(1e-3, 0, 0, 0, 0, 0), TwistFrame::kBase));
  for (int i = 0; i < 100; ++i) {  // 1 s, far more than the 0.1 mm left needs
    f.clock->advance(0.01);
    StagePose p;
    ASSERT_TRUE(f.stage->getPose(&p));
    EXPECT_TRUE(l.contains(p)) << p.toString();
    EXPECT_TRUE(l.contains(toStagePose(f.stage->platformPoseAt(f.clock->now()))));
  }
  StagePose p;
  ASSERT_TRUE(f.stage->getPose(&p));
  EXPECT_NEAR(p.x, l.max.x, 1e-9);
  EXPECT_NEAR(trans(f.stage->platformPoseAt(f.clock->now())).x(), l.max.x, 1e-12);
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kStopped);
  EXPECT_EQ(f.stage->limitInterventions(), 1);

  // A rotation about z towards +15 deg stops there too; moving away from a boundary is allowed.
  ASSERT_TRUE(f.stage->setVelocity(twist(-1e-4, 0, 0, 0, 0, 0.05), TwistFrame::kBase));
  f.clock->advance(2.0);
  ASSERT_TRUE(f.stage->getPose(&p));
  EXPECT_NEAR(p.rz_deg, 15.0, rad2deg(1e-6));
  EXPECT_LT(p.x, l.max.x - 1e-6);
  EXPECT_TRUE(l.contains(p));
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kStopped);
  EXPECT_EQ(f.stage->limitInterventions(), 2);

  // A command pointing out of a boundary the stage sits on does not move it at all.
  const vpHomogeneousMatrix M = f.stage->platformPoseAt(f.clock->now());
  ASSERT_TRUE(f.stage->setVelocity(twist(0, 0, 0, 0, 0, 0.05), TwistFrame::kBase));
  f.clock->advance(0.5);
  expectSameMatrix(f.stage->platformPoseAt(f.clock->now()), M, 1e-15);
  EXPECT_EQ(f.stage->limitInterventions(), 3);
}

// ---------------------------------------------------------------------------------------------------
// Velocity watchdog

// Stage defaults (no Fixture: the watchdog is on as the SimulatedStage ships).
TEST(SimulatedStage, VelocityCommandNotRenewedStopsAfterTheCommandTimeoutAndTheRamp) {
  auto clock = std::make_shared<SimulatedClock>(0.0);
  SimulatedStage stage(clock);
  const double T = SimulatedStageOptions{}.command_timeout;
  const double v = 100e-6, ramp = v / stage.limits().max_linear_acceleration;  // 10 ms
  ASSERT_TRUE(stage.setVelocity(twist(v, 0, 0, 0, 0, 0), TwistFrame::kBase));
  clock->advance(T - 1e-3);
  EXPECT_EQ(stage.moveStatus(), MoveStatus::kVelocityControl);
  clock->advance(1e-3 + ramp + 1e-3);
  EXPECT_EQ(stage.moveStatus(), MoveStatus::kStopped);
  StagePose p;
  ASSERT_TRUE(stage.getPose(&p));
  // The lag of the ramp up is made up by the ramp down: v T exactly, to the resolution.
  EXPECT_NEAR(p.x, v * T, 1e-9);
  clock->advance(60);
  StagePose later;
  ASSERT_TRUE(stage.getPose(&later));
  EXPECT_EQ(later.x, p.x);
  EXPECT_EQ(stage.moveStatus(), MoveStatus::kStopped);
}

TEST(SimulatedStage, RenewedVelocityCommandKeepsMoving) {
  auto clock = std::make_shared<SimulatedClock>(0.0);
  SimulatedStage stage(clock);
  const double v = 100e-6, ramp = v / stage.limits().max_linear_acceleration;
  const double period = 0.9 * SimulatedStageOptions{}.command_timeout;
  for (int k = 0; k < 20; ++k) {
    ASSERT_TRUE(stage.setVelocity(twist(v, 0, 0, 0, 0, 0), TwistFrame::kBase));
    clock->advance(period);
    ASSERT_EQ(stage.moveStatus(), MoveStatus::kVelocityControl) << "after renewal " << k;
  }
  StagePose p;
  ASSERT_TRUE(stage.getPose(&p));
  EXPECT_NEAR(p.x, v * (20 * period - ramp / 2), 1e-9);  // one ramp up, never slowed down
}

TEST(SimulatedStage, TravelWithoutRenewalIsBoundedByTheCommandTimeoutTimesTheSpeed) {
  auto clock = std::make_shared<SimulatedClock>(0.0);
  SimulatedStage stage(clock);
  const StageLimits& l = stage.limits();
  ASSERT_TRUE(stage.setCommandTimeout(0.2));
  EXPECT_EQ(stage.commandTimeout(), 0.2);
  // Full speed in x and about z: the worst case.
  ASSERT_TRUE(stage.setVelocity(twist(1, 0, 0, 0, 0, 1), TwistFrame::kBase));
  clock->advance(10);
  EXPECT_EQ(stage.moveStatus(), MoveStatus::kStopped);
  EXPECT_EQ(stage.watchdogStops(), 1);
  StagePose p;
  ASSERT_TRUE(stage.getPose(&p));
  const double vmax = l.max_linear_speed, wmax = l.max_angular_speed;
  const double travel = 0.2 * vmax + vmax * vmax / (2 * l.max_linear_acceleration);
  EXPECT_LE(std::abs(p.x), travel + 1e-9);
  EXPECT_GE(std::abs(p.x), 0.2 * vmax - 1e-9);  // it did run until the timeout
  EXPECT_LE(std::abs(deg2rad(p.rz_deg)), 0.2 * wmax + wmax * wmax / (2 * l.max_angular_acceleration) + 1e-6);
}

TEST(SimulatedStage, CommandTimeoutIsValidatedAndInfinityDisablesTheWatchdog) {
  Fixture f({}, true);
  for (double bad : {0.0, -1.0, std::numeric_limits<double>::quiet_NaN()})
    EXPECT_EQ(f.stage->setCommandTimeout(bad).code(), StatusCode::kInvalidArgument) << bad;
  EXPECT_EQ(f.stage->commandTimeout(), SimulatedStageOptions{}.command_timeout);  // unchanged
  ASSERT_TRUE(f.stage->setCommandTimeout(std::numeric_limits<double>::infinity()));
  ASSERT_TRUE(f.stage->setVelocity(twist(1e-4, 0, 0, 0, 0, 0), TwistFrame::kBase));
  f.clock->advance(30);
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kVelocityControl);
  EXPECT_EQ(f.stage->watchdogStops(), 0);
  SimulatedStageOptions o;
  o.command_timeout = 0;
  EXPECT_THROW(SimulatedStage(f.clock, o), Error);
}

TEST(SimulatedStage, ShorterCommandTimeoutAppliesToTheCommandInProgress) {
  Fixture f({}, true);
  ASSERT_TRUE(f.stage->setVelocity(twist(1e-4, 0, 0, 0, 0, 0), TwistFrame::kBase));
  f.clock->advance(0.1);
  ASSERT_TRUE(f.stage->setCommandTimeout(0.15));  // counted from the command, 0.05 s from now
  f.clock->advance(0.05 + 0.01 + 1e-3);           // + the 10 ms ramp down
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kStopped);
  EXPECT_NEAR(f.stage->currentPose().x, 1e-4 * 0.15, 1e-9);
}

TEST(SimulatedStage, WatchdogStopDoesNotDependOnTheQueries) {
  auto run = [](bool observe) {
    Fixture f({}, true);
    EXPECT_TRUE(f.stage->setVelocity(twist(3e-4, -1e-4, 2e-4, 0.01, 0.02, -0.01), TwistFrame::kPlatform));
    if (observe)
      for (double t = 0; t < 1.0; t += 0.0137) {
        f.clock->advance(0.0137);
        f.stage->platformPoseAt(f.clock->now() - 0.005);
        f.stage->moveStatus();
      }
    f.clock->advance(2.0 - f.clock->now());
    EXPECT_EQ(f.stage->watchdogStops(), 1);
    return f.stage->platformPoseAt(f.clock->now());
  };
  expectSameMatrix(run(true), run(false), 0.0);
}

// ---------------------------------------------------------------------------------------------------
// Faults

struct MovingFixture : Fixture {
  MovingFixture() {
    EXPECT_TRUE(stage->setVelocity(twist(2e-4, 0, 0, 0, 0, 0), TwistFrame::kBase));
    clock->advance(0.2);
  }
  // The platform must not move any more.
  void expectStopped() {
    EXPECT_EQ(stage->moveStatus(), MoveStatus::kStopped);
    const vpHomogeneousMatrix M = stage->platformPoseAt(clock->now());
    clock->advance(0.5);
    expectSameMatrix(stage->platformPoseAt(clock->now()), M, 0.0);
  }
};

TEST(SimulatedStage, TimeoutFaultAnswersTimeoutAfterTheTimeoutAndStops) {
  MovingFixture f;
  f.stage->injectFault(StageFault::kTimeout, 2);
  const double t0 = f.clock->now();
  StagePose p;
  EXPECT_EQ(f.stage->getPose(&p).code(), StatusCode::kTimeout);
  EXPECT_DOUBLE_EQ(f.clock->now() - t0, SimulatedStageOptions{}.fault_timeout_delay);
  f.expectStopped();
  const vpHomogeneousMatrix M = f.stage->platformPoseAt(f.clock->now());
  EXPECT_EQ(f.stage->move({1e-3, 0, 0, 0, 0, 0}).code(), StatusCode::kTimeout);  // the second: does nothing
  f.expectStopped();
  expectSameMatrix(f.stage->platformPoseAt(f.clock->now()), M, 0.0);
  EXPECT_TRUE(f.stage->getPose(&p));  // the link is back
}

TEST(SimulatedStage, CommunicationFaultAnswersAndStops) {
  MovingFixture f;
  f.stage->injectFault(StageFault::kCommunicationFailed);
  const double t0 = f.clock->now();
  EXPECT_EQ(f.stage->setVelocity(twist(1e-4, 0, 0, 0, 0, 0), TwistFrame::kBase).code(),
            StatusCode::kCommunicationFailed);
  EXPECT_EQ(f.clock->now(), t0);
  f.expectStopped();
  EXPECT_TRUE(f.stage->setVelocity(twist(1e-4, 0, 0, 0, 0, 0), TwistFrame::kBase));
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kVelocityControl);
}

TEST(SimulatedStage, BusyFaultAnswersBusyAndStops) {
  MovingFixture f;
  f.stage->injectFault(StageFault::kBusy);
  EXPECT_EQ(f.stage->setPivot({0, 0, 1e-3}, PivotMode::kRelative).code(), StatusCode::kBusy);
  EXPECT_TRUE(f.stage->pivot().isZero(0));
  f.expectStopped();
  EXPECT_TRUE(f.stage->move({1e-4, 0, 0, 0, 0, 0}));
}

TEST(SimulatedStage, EndstopFaultStopsTheMotionAfterTheDelayAndIsReportedOnce) {
  Fixture f;
  const double v = 0.5e-3, a = f.stage->limits().max_linear_acceleration, ta = v / a;
  f.stage->injectFault(StageFault::kEndstop, 1, 0.2);
  ASSERT_TRUE(f.stage->setVelocity(twist(v, 0, 0, 0, 0, 0), TwistFrame::kBase));
  f.clock->advance(0.15);
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kVelocityControl);
  f.clock->advance(0.85);
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kStopped);
  // Stopped where it was 0.2 s into the motion.
  EXPECT_NEAR(trans(f.stage->platformPoseAt(f.clock->now())).x(), v * (0.2 - ta / 2), 1e-15);
  StagePose p;
  EXPECT_EQ(f.stage->getPose(&p).code(), StatusCode::kEndstopReached);
  EXPECT_NEAR(p.x, v * (0.2 - ta / 2), 1e-9);  // the pose is still filled
  EXPECT_TRUE(f.stage->getPose(&p));           // reported once

  // A blocking move into an endstop returns at the endstop with the error.
  f.stage->injectFault(StageFault::kEndstop, 1, 0.3);
  const double t0 = f.clock->now();
  EXPECT_EQ(f.stage->move({2e-3, 0, 0, 0, 0, 0}).code(), StatusCode::kEndstopReached);
  EXPECT_NEAR(f.clock->now() - t0, 0.3, 1e-12);
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kStopped);
  ASSERT_TRUE(f.stage->getPose(&p));
  EXPECT_GT(p.x, v * (0.2 - ta / 2));
  EXPECT_LT(p.x, 2e-3);
  EXPECT_TRUE(f.stage->move({2e-3, 0, 0, 0, 0, 0}));  // the fault is used up
  ASSERT_TRUE(f.stage->getPose(&p));
  EXPECT_NEAR(p.x, 2e-3, 1e-15);
}

TEST(SimulatedStage, LosingTheReferenceStopsAndRefusesMotionUntilReferenced) {
  MovingFixture f;
  f.stage->injectFault(StageFault::kNotReferenced);
  EXPECT_FALSE(f.stage->isReferenced());
  f.expectStopped();
  EXPECT_EQ(f.stage->move({1e-3, 0, 0, 0, 0, 0}).code(), StatusCode::kNotReferenced);
  EXPECT_EQ(f.stage->setVelocity(twist(1e-4, 0, 0, 0, 0, 0), TwistFrame::kBase).code(),
            StatusCode::kNotReferenced);
  StagePose p;
  EXPECT_EQ(f.stage->getPose(&p).code(), StatusCode::kNotReferenced);
  f.expectStopped();
  ASSERT_TRUE(f.stage->reference());
  EXPECT_TRUE(f.stage->isReferenced());
  ASSERT_TRUE(f.stage->getPose(&p));
  EXPECT_EQ(p.toArray(), StagePose{}.toArray());
}

// ---------------------------------------------------------------------------------------------------
// Moves: the trapezoidal profile

TEST(SimulatedStage, TrapezoidalMoveTakesTheAnalyticTime) {
  Fixture f;
  const StageLimits& l = f.stage->limits();
  const double vmax = l.max_linear_speed, amax = l.max_linear_acceleration;
  // Long move: accelerate to vmax, cruise, decelerate: T = D / vmax + vmax / amax.
  const double D = 2e-3;
  double t0 = f.clock->now();
  ASSERT_TRUE(f.stage->move({D, 0, 0, 0, 0, 0}));
  EXPECT_NEAR(f.clock->now() - t0, D / vmax + vmax / amax, 1e-12);
  // Short move (D < vmax^2 / amax): a triangle, T = 2 sqrt(D / amax).
  const double d = 40e-6;
  t0 = f.clock->now();
  ASSERT_TRUE(f.stage->move({D - d, 0, 0, 0, 0, 0}));
  EXPECT_NEAR(f.clock->now() - t0, 2 * std::sqrt(d / amax), 1e-12);

  // Non-blocking: the profile itself, x(t) = a t^2 / 2 while accelerating, D / 2 at mid-time.
  Fixture g;
  ASSERT_TRUE(g.stage->move({0, D, 0, 0, 0, 0}, {false, 0}));
  EXPECT_EQ(g.stage->moveStatus(), MoveStatus::kMoving);
  g.clock->advance(0.05);
  EXPECT_NEAR(trans(g.stage->platformPoseAt(g.clock->now())).y(), 0.5 * amax * 0.05 * 0.05, 1e-15);
  g.clock->advance((D / vmax + vmax / amax) / 2 - 0.05);
  EXPECT_NEAR(trans(g.stage->platformPoseAt(g.clock->now())).y(), D / 2, 1e-15);
  g.clock->advance(1.1);
  EXPECT_EQ(g.stage->moveStatus(), MoveStatus::kStopped);
  EXPECT_EQ(trans(g.stage->platformPoseAt(g.clock->now())).y(), D);
}

TEST(SimulatedStage, SixCoordinatesMoveSynchronouslyOnTheSlowestAxisTime) {
  Fixture f;
  const StageLimits& l = f.stage->limits();
  // x: 2 mm takes 2.1 s; rz: 5 deg alone would take 0.5 + 0.1 s. Both end together at 2.1 s.
  const StagePose target{2e-3, 0, 0, 0, 0, 5};
  ASSERT_TRUE(f.stage->move(target, {false, 0}));
  const double T = 2e-3 / l.max_linear_speed + l.max_linear_speed / l.max_linear_acceleration;
  for (double frac : {0.02, 0.3, 0.5, 0.77}) {
    const double t = frac * T;
    f.clock->advance(t - f.clock->now());
    const StagePose p = toStagePose(f.stage->platformPoseAt(t));
    EXPECT_NEAR(p.rz_deg / onGridDeg(5), p.x / 2e-3, 1e-12) << "at " << t << " s";
  }
  f.clock->advance(T - f.clock->now() - 1e-6);
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kMoving);
  f.clock->advance(2e-6);
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kStopped);

  // The rotation is the slowest when it is long: 12 deg = 0.209 rad at 0.1745 rad/s: 1.2 + 0.1 s.
  Fixture g;
  const double t0 = g.clock->now();
  ASSERT_TRUE(g.stage->move({1e-4, 0, 0, 0, 0, 12}));
  EXPECT_NEAR(g.clock->now() - t0,
              deg2rad(onGridDeg(12)) / l.max_angular_speed + l.max_angular_speed / l.max_angular_acceleration,
              1e-12);
}

TEST(SimulatedStage, HoldTimeAndMoveStatus) {
  Fixture f;
  const double t0 = f.clock->now();
  ASSERT_TRUE(f.stage->move({1e-4, 0, 0, 0, 0, 0}, {true, 0.5}));
  EXPECT_NEAR(f.clock->now() - t0, 2 * std::sqrt(1e-4 / 1e-2) + 0.5, 1e-12);
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kStopped);
  ASSERT_TRUE(f.stage->move({2e-4, 0, 0, 0, 0, 0}, {true, -1}));  // hold until the next command
  f.clock->advance(100);
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kHolding);
  ASSERT_TRUE(f.stage->stop());
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kStopped);
}

// ---------------------------------------------------------------------------------------------------
// Pivot kinematics

TEST(SimulatedStage, RotatingAboutARelativePivotKeepsItFixedInF) {
  SimulatedStageOptions o;
  o.pivot = {1e-3, -0.5e-3, 2e-3};
  o.initial_pose = {0.3e-3, 0.2e-3, -0.1e-3, 0, 0, 0};
  Fixture f(o);
  const Vec3 q = apply(f.stage->platformPoseAt(0), o.pivot);  // the pivot in F: c + t
  EXPECT_LT((q - (o.pivot + Vec3(0.3e-3, 0.2e-3, -0.1e-3))).norm(), 1e-18);
  // A move that changes only the rotation: the pivot stays where it is along the whole path.
  ASSERT_TRUE(f.stage->move({0.3e-3, 0.2e-3, -0.1e-3, 3, -2, 10}, {false, 0}));
  for (int i = 0; i < 12; ++i) {
    f.clock->advance(0.1);
    const vpHomogeneousMatrix M = f.stage->platformPoseAt(f.clock->now());
    EXPECT_LT((apply(M, o.pivot) - q).norm(), 1e-15);
  }
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kStopped);
  const StagePose p = toStagePose(f.stage->platformPoseAt(f.clock->now()));
  EXPECT_NEAR(p.rz_deg, onGridDeg(10), 1e-12);
  // A pure rotation twist does the same, in either frame.
  for (TwistFrame frame : {TwistFrame::kBase, TwistFrame::kPlatform}) {
    ASSERT_TRUE(f.stage->setVelocity(twist(0, 0, 0, 0.02, -0.03, 0.05), frame));
    f.clock->advance(0.5);
    EXPECT_LT((apply(f.stage->platformPoseAt(f.clock->now()), o.pivot) - q).norm(), 1e-15);
  }
}

TEST(SimulatedStage, RotatingAboutAFixedPivotKeepsItFixedInF) {
  SimulatedStageOptions o;
  o.pivot = {-1e-3, 0.7e-3, 1.5e-3};
  o.pivot_mode = PivotMode::kFixed;
  o.initial_pose = {0.4e-3, -0.2e-3, 0.1e-3, 1, 0, 0};
  Fixture f(o);
  const Vec3 X =
      (rot(f.stage->platformPoseAt(0)).transpose() * (o.pivot - trans(f.stage->platformPoseAt(0))));
  for (TwistFrame frame : {TwistFrame::kBase, TwistFrame::kPlatform}) {
    ASSERT_TRUE(f.stage->setVelocity(twist(0, 0, 0, -0.03, 0.02, 0.06), frame));
    for (int i = 0; i < 5; ++i) {
      f.clock->advance(0.1);
      // The platform point that was at c is still at c.
      EXPECT_LT((apply(f.stage->platformPoseAt(f.clock->now()), X) - o.pivot).norm(), 1e-15);
    }
  }
}

TEST(SimulatedStage, ConstantBaseTwistAboutTheRelativePivotIsReproduced) {
  SimulatedStageOptions o;
  o.pivot = {0.5e-3, 0.2e-3, 1e-3};
  o.initial_pose = {-1e-3, 0.5e-3, 0.2e-3, 1, -1, 2};
  Fixture f(o);
  const StageLimits& l = f.stage->limits();
  const vpHomogeneousMatrix M0 = f.stage->platformPoseAt(0);
  const Vec3 v(0.2e-3, -0.1e-3, 0.05e-3), w(0.01, -0.02, 0.03);
  ASSERT_TRUE(f.stage->setVelocity(twist(v.x(), v.y(), v.z(), w.x(), w.y(), w.z()), TwistFrame::kBase));
  const double T = 2.0;
  f.clock->advance(T);
  const vpHomogeneousMatrix M = f.stage->platformPoseAt(T);
  // The pivot goes straight at v, the rotation is one exponential; the ramps lag by half their duration.
  const double ta_v = v.norm() / l.max_linear_acceleration, ta_w = w.norm() / l.max_angular_acceleration;
  const Vec3 q_expected = apply(M0, o.pivot) + v * (T - ta_v / 2);
  const Mat3 R_expected = expRot(w * (T - ta_w / 2)) * rot(M0);
  EXPECT_LT((apply(M, o.pivot) - q_expected).norm(), 1e-12);
  EXPECT_LT(rotationAngle(rot(M) * R_expected.transpose()), 1e-12);
}

TEST(SimulatedStage, ConstantBaseTwistAboutTheFixedPivotIsOneScrewMotion) {
  SimulatedStageOptions o;
  o.pivot = {0.5e-3, -0.3e-3, 2e-3};
  o.pivot_mode = PivotMode::kFixed;
  Fixture f(o);
  const Vec3 v(-0.1e-3, 0.2e-3, 0.1e-3), w(0.02, 0.01, -0.04);
  ASSERT_TRUE(f.stage->setVelocity(twist(v.x(), v.y(), v.z(), w.x(), w.y(), w.z()), TwistFrame::kBase));
  f.clock->advance(0.2);  // past both ramps
  const vpHomogeneousMatrix M1 = f.stage->platformPoseAt(0.2);
  f.clock->advance(1.5);
  const vpHomogeneousMatrix M2 = f.stage->platformPoseAt(1.7);
  // Spatial twist at F's origin (v - w x c, w), integrated in closed form (Rodrigues and the V matrix).
  const Vec3 rho = (v - w.cross(o.pivot)) * 1.5, phi = w * 1.5;
  const double th = phi.norm();
  const Mat3 W = (Mat3() << 0, -phi.z(), phi.y(), phi.z(), 0, -phi.x(), -phi.y(), phi.x(), 0).finished();
  const Mat3 V =
      Mat3::Identity() + (1 - std::cos(th)) / (th * th) * W + (th - std::sin(th)) / (th * th * th) * W * W;
  Eigen::Matrix4d E = Eigen::Matrix4d::Identity();
  E.topLeftCorner<3, 3>() = expRot(phi);
  E.topRightCorner<3, 1>() = V * rho;
  expectSameMatrix(M2, toVisp(E) * M1, 1e-13);
}

TEST(SimulatedStage, PlatformAndBaseTwistsAgreeAfterTransforming) {
  SimulatedStageOptions o;
  o.initial_pose = {0.2e-3, -0.4e-3, 0.1e-3, 4, -3, 12};
  o.pivot = {0.3e-3, 0.1e-3, 0.5e-3};
  for (PivotMode mode : {PivotMode::kRelative, PivotMode::kFixed}) {
    SCOPED_TRACE(mode == PivotMode::kRelative ? "relative pivot" : "fixed pivot");
    o.pivot_mode = mode;
    const Mat3 R = rot(Fixture(o).stage->platformPoseAt(0));
    const Vec3 vP(0.1e-3, 0.2e-3, -0.05e-3), wP(0.02, -0.01, 0.03);
    const Vec3 vF = R * vP, wF = R * wP;

    // Instantaneously: the same spatial twist.
    Fixture a(o), b(o);
    const vpColVector cmdP = twist(vP.x(), vP.y(), vP.z(), wP.x(), wP.y(), wP.z());
    const vpColVector cmdF = twist(vF.x(), vF.y(), vF.z(), wF.x(), wF.y(), wF.z());
    const vpColVector xiP = a.stage->jacobian(TwistFrame::kPlatform) * cmdP;
    const vpColVector xiF = b.stage->jacobian(TwistFrame::kBase) * cmdF;
    for (int i = 0; i < 6; ++i) EXPECT_NEAR(xiP[i], xiF[i], 1e-17 + 1e-13 * std::abs(xiF[i]));

    // A pure translation keeps R: the same motion over a finite time.
    ASSERT_TRUE(a.stage->setVelocity(twist(vP.x(), vP.y(), vP.z(), 0, 0, 0), TwistFrame::kPlatform));
    ASSERT_TRUE(b.stage->setVelocity(twist(vF.x(), vF.y(), vF.z(), 0, 0, 0), TwistFrame::kBase));
    a.clock->advance(1.0);
    b.clock->advance(1.0);
    expectSameMatrix(a.stage->platformPoseAt(1.0), b.stage->platformPoseAt(1.0), 1e-15);
    // With a relative pivot a pure rotation keeps its axis in F too (R w_P = w_F stays constant). Stop
    // first: while the translation ramps down, v_P turns with the platform and v_F does not.
    if (mode == PivotMode::kRelative) {
      ASSERT_TRUE(a.stage->stop());
      ASSERT_TRUE(b.stage->stop());
      ASSERT_TRUE(a.stage->setVelocity(twist(0, 0, 0, wP.x(), wP.y(), wP.z()), TwistFrame::kPlatform));
      ASSERT_TRUE(b.stage->setVelocity(twist(0, 0, 0, wF.x(), wF.y(), wF.z()), TwistFrame::kBase));
      a.clock->advance(1.0);
      b.clock->advance(1.0);
      expectSameMotion(a.stage->platformPoseAt(2.0), b.stage->platformPoseAt(2.0), 1e-15, 1e-12);
    }
  }
}

TEST(SimulatedStage, JacobianMatchesTheMeasuredPlatformTwist) {
  SimulatedStageOptions o;
  o.initial_pose = {0.2e-3, 0.1e-3, -0.1e-3, -2, 3, 5};
  o.pivot = {0.4e-3, -0.2e-3, 1e-3};
  for (PivotMode mode : {PivotMode::kRelative, PivotMode::kFixed}) {
    for (TwistFrame frame : {TwistFrame::kBase, TwistFrame::kPlatform}) {
      o.pivot_mode = mode;
      Fixture f(o);
      const vpColVector cmd = twist(0.1e-3, -0.2e-3, 0.05e-3, 0.02, 0.01, -0.03);
      ASSERT_TRUE(f.stage->setVelocity(cmd, frame));
      const double h = 1e-4;
      f.clock->advance(0.1 - h);  // past the ramps
      const vpHomogeneousMatrix A = f.stage->platformPoseAt(0.1 - h);
      const vpHomogeneousMatrix B = f.stage->platformPoseAt(0.1 + h);  // predicted
      f.clock->advance(h);
      const vpColVector xi = f.stage->jacobian(frame) * cmd;
      // The spatial twist that carries A to B over 2h: B A^-1 = exp(2h xi) (central, so the change of the
      // twist along the way cancels to first order).
      const vpColVector measured = vpExponentialMap::inverse(B * A.inverse(), 2 * h);
      for (int i = 0; i < 6; ++i)
        EXPECT_NEAR(measured[i], xi[i], 1e-13) << i << " mode " << int(mode) << " frame " << int(frame);
    }
  }
}

TEST(SimulatedStage, ChangingThePivotDoesNotMoveThePlatform) {
  SimulatedStageOptions o;
  o.initial_pose = {0.5e-3, -0.3e-3, 0.2e-3, 2, -3, 7};
  Fixture f(o);
  const vpHomogeneousMatrix M0 = f.stage->platformPoseAt(0);
  StagePose before;
  ASSERT_TRUE(f.stage->getPose(&before));
  const Vec3 c(1e-3, 0.5e-3, 1.5e-3);
  for (PivotMode mode : {PivotMode::kFixed, PivotMode::kRelative}) {
    ASSERT_TRUE(f.stage->setPivot(c, mode));
    EXPECT_EQ(f.stage->pivotMode(), mode);
    EXPECT_EQ(f.stage->pivot(), c);
    f.clock->advance(0.3);
    expectSameMatrix(f.stage->platformPoseAt(f.clock->now()), M0, 0.0);
    StagePose after;
    ASSERT_TRUE(f.stage->getPose(&after));
    // Same rotation, the translation of the new chart: t = p - c + R c.
    const Vec3 t = trans(M0) - c + rot(M0) * c;
    expectSamePose(after, {t.x(), t.y(), t.z(), before.rx_deg, before.ry_deg, before.rz_deg}, 0.5e-9,
                   rad2deg(0.5e-6));
    EXPECT_GT(std::abs(after.x - before.x), 1e-6);  // the reported pose did change
    // The chart and its inverse are exact; the report differs from them by the quantization only.
    const StagePose exact = poseFromPlatform(M0, c);
    expectSameMatrix(platformFromPose(exact, c), M0, 1e-17);
    expectSamePose(after, exact, 0.5e-9, rad2deg(0.5e-6));
  }
  // Not while moving, and not to a chart in which the current pose is outside the limits.
  ASSERT_TRUE(f.stage->setVelocity(twist(1e-5, 0, 0, 0, 0, 0), TwistFrame::kBase));
  EXPECT_EQ(f.stage->setPivot(Vec3::Zero(), PivotMode::kRelative).code(), StatusCode::kBusy);
  ASSERT_TRUE(f.stage->stop());
  EXPECT_EQ(f.stage->setPivot({0, 0, 0.2}, PivotMode::kRelative).code(), StatusCode::kPoseUnreachable);
  EXPECT_EQ(f.stage->pivot(), c);
}

// ---------------------------------------------------------------------------------------------------
// Resolution, referencing, determinism, lazy integration

TEST(SimulatedStage, PositionsAreQuantizedToTheResolution) {
  Fixture f;
  const StagePose target{1.2345678912e-3, -0.98765432101e-3, 0.1234567e-3,
                         1.234567891,     -2.3456789,        3.14159265};
  ASSERT_TRUE(f.stage->move(target));
  StagePose p;
  ASSERT_TRUE(f.stage->getPose(&p));
  const auto a = p.toArray(), b = target.toArray();
  for (int i = 0; i < 6; ++i) {
    const double res = i < 3 ? 1e-9 : 1e-6, value = i < 3 ? a[i] : deg2rad(a[i]);
    const double want = i < 3 ? b[i] : deg2rad(b[i]);
    EXPECT_NEAR(value / res, std::round(value / res), 1e-6) << i;  // on the grid
    EXPECT_LE(std::abs(value - want), 0.5 * res * (1 + 1e-9)) << i;
    EXPECT_GT(std::abs(a[i] - b[i]), 0) << i;  // these targets are off the grid: rounding happened
  }
  // The platform went to the quantized target, not to the requested one.
  expectSameMatrix(f.stage->platformPoseAt(f.clock->now()), toHomogeneous(p), 1e-15);
  // While moving under velocity control the report is quantized too, the ground truth is not.
  ASSERT_TRUE(f.stage->setVelocity(twist(1.2345e-4, 0, 0, 0, 0, 0), TwistFrame::kBase));
  f.clock->advance(0.1234567);
  ASSERT_TRUE(f.stage->getPose(&p));
  EXPECT_NEAR(p.x / 1e-9, std::round(p.x / 1e-9), 1e-6);
  EXPECT_GT(std::abs(trans(f.stage->platformPoseAt(f.clock->now())).x() - p.x), 0);
}

TEST(SimulatedStage, UnreferencedStageRefusesMotionAndReferencingTakesTime) {
  SimulatedStageOptions o;
  o.referenced = false;
  o.initial_pose = {2e-3, 0, 0, 0, 0, 0};
  Fixture f(o);
  EXPECT_FALSE(f.stage->isReferenced());
  EXPECT_EQ(f.stage->move({0, 0, 0, 0, 0, 0}).code(), StatusCode::kNotReferenced);
  EXPECT_EQ(f.stage->move({0, 0, 0, 0, 0, 0}, {false, 0}).code(), StatusCode::kNotReferenced);
  EXPECT_EQ(f.stage->setVelocity(twist(1e-4, 0, 0, 0, 0, 0), TwistFrame::kBase).code(),
            StatusCode::kNotReferenced);
  f.clock->advance(1);
  EXPECT_EQ(trans(f.stage->platformPoseAt(1)).x(), 2e-3);
  EXPECT_EQ(f.stage->moveStatus(), MoveStatus::kStopped);
  const double t0 = f.clock->now();
  ASSERT_TRUE(f.stage->reference());
  // Finding the marks, then 2 mm back to zero on the trapezoid.
  EXPECT_NEAR(f.clock->now() - t0, o.reference_duration + 2e-3 / 1e-3 + 1e-3 / 1e-2, 1e-12);
  EXPECT_TRUE(f.stage->isReferenced());
  expectSameMatrix(f.stage->platformPoseAt(f.clock->now()), vpHomogeneousMatrix(), 0.0);
  EXPECT_TRUE(f.stage->move({1e-3, 0, 0, 0, 0, 0}));
}

TEST(SimulatedStage, SameCommandsGiveTheSamePosesWhateverTheQueries) {
  // Observing the stage (at any times, as often as wanted) must not change its motion, not even by
  // rounding: the integration substeps depend on the commands only.
  auto run = [](bool observe) {
    SimulatedStageOptions o;
    o.pivot = {0.1e-3, 0.2e-3, 0.3e-3};
    Fixture f(o);
    StagePose p;
    auto look = [&](double from, double to) {
      if (!observe) return;
      for (double t = from; t < to; t += 0.0173) f.stage->platformPoseAt(t);
      f.stage->getPose(&p);
      f.stage->moveStatus();
    };
    f.stage->move({1e-3, -0.5e-3, 0.2e-3, 1, 2, -3}, {false, 0});
    f.clock->advance(1.0);
    look(0, 1.0);
    f.stage->setVelocity(twist(1e-4, 2e-4, -1e-4, 0.01, 0.02, -0.01), TwistFrame::kPlatform);
    f.clock->advance(0.7);
    look(1.0, 1.7);
    f.stage->setVelocity(twist(-1e-4, 0, 1e-4, 0, 0, 0.03), TwistFrame::kBase);
    f.clock->advance(1.3);
    look(1.7, 3.0);
    return f.stage->platformPoseAt(f.clock->now());
  };
  const vpHomogeneousMatrix blind = run(false);
  expectSameMatrix(run(true), blind, 0.0);
  expectSameMatrix(run(true), run(true), 0.0);
  EXPECT_GT(trans(blind).norm(), 1e-4);  // it did move
}

TEST(SimulatedStage, GroundTruthLooksAheadAndBackWithoutChangingTheMotion) {
  Fixture f;
  ASSERT_TRUE(f.stage->setVelocity(twist(0.5e-3, 0, 0, 0, 0, 0), TwistFrame::kBase));
  f.clock->advance(0.5);
  const double ta = 0.5e-3 / 1e-2;
  // Ahead of the clock: predicted as if no command came, then committed identically.
  EXPECT_NEAR(trans(f.stage->platformPoseAt(0.9)).x(), 0.5e-3 * (0.9 - ta / 2), 1e-15);
  EXPECT_NEAR(f.stage->currentPose().x, 0.5e-3 * (0.5 - ta / 2), 0.5e-9);  // the prediction is not committed
  // Back in time: interpolated from the recorded 1 ms substeps, exact at constant speed, within
  // a h^2 / 8 = 1.25 nm of the parabola during the ramp.
  EXPECT_NEAR(trans(f.stage->platformPoseAt(0.3)).x(), 0.5e-3 * (0.3 - ta / 2), 1e-15);
  EXPECT_NEAR(trans(f.stage->platformPoseAt(0.0205)).x(), 0.5 * 1e-2 * 0.0205 * 0.0205, 1e-2 * 1e-6 / 8);
  f.clock->advance(0.4);
  EXPECT_NEAR(trans(f.stage->platformPoseAt(0.9)).x(), 0.5e-3 * (0.9 - ta / 2), 1e-15);
}

TEST(SimulatedStage, InvalidOptionsThrow) {
  auto clock = std::make_shared<SimulatedClock>();
  SimulatedStageOptions o;
  o.limits.max_linear_speed = 0;
  EXPECT_THROW(SimulatedStage(clock, o), Error);
  o = {};
  o.limits.min.x = 1e-3;  // zero must be inside
  EXPECT_THROW(SimulatedStage(clock, o), Error);
  o = {};
  o.initial_pose.z = 4e-3;
  EXPECT_THROW(SimulatedStage(clock, o), Error);
  o = {};
  o.velocity_substep = -1;
  EXPECT_THROW(SimulatedStage(clock, o), Error);
  EXPECT_THROW(SimulatedStage(nullptr, {}), Error);
  Fixture f;
  EXPECT_THROW(f.stage->injectFault(StageFault::kBusy, 0), Error);
}

// ---------------------------------------------------------------------------------------------------
// The simulation wiring (simulation.cpp): one clock, the stage carrying the sample under the SEM

TEST(Simulation, SemFromStageBaseFollowsTheFramesContract) {
  const double W0 = 5e-3;
  const vpHomogeneousMatrix cMf = semFromStageBase(W0);
  EXPECT_LT((apply(cMf, Vec3::Zero()) - Vec3(0, 0, W0)).norm(), 1e-18);  // F's origin on the axis at W0
  EXPECT_LT((rot(cMf) * Vec3::UnitX() - Vec3::UnitX()).norm(), 1e-18);   // x_F = x_c
  EXPECT_LT((rot(cMf) * Vec3::UnitY() + Vec3::UnitY()).norm(), 1e-18);   // y_F = -y_c
  EXPECT_LT((rot(cMf) * Vec3::UnitZ() + Vec3::UnitZ()).norm(), 1e-18);   // z_F = -z_c
  // Raising the stage by z brings the sample closer: cZ = W0 - z.
  EXPECT_NEAR(apply(cMf, Vec3(0, 0, 1e-4)).z(), W0 - 1e-4, 1e-18);
}

Scene smallScene() {
  Scene scene;
  scene.sem.width = 96;
  scene.sem.height = 64;
  scene.sem.scan_speed = 1;
  scene.sem.drift_speed = 0;
  scene.stage.initial_pose = {0.1e-3, -0.2e-3, 0.05e-3, 0.5, -0.5, 2};
  return scene;
}

std::shared_ptr<const SampleTexture> noiseTexture() {
  cv::Mat grey(64, 64, CV_8UC1);
  cv::RNG rng(7);
  rng.fill(grey, cv::RNG::UNIFORM, 0, 256);
  return makeRasterTexture(grey, 20e-9);
}

TEST(Simulation, StageAndSemShareOneClockAndTheSampleRidesOnThePlatform) {
  Simulation sim = makeSimulation(smallScene(), noiseTexture());
  ASSERT_TRUE(sim.clock && sim.stage && sim.sem);
  StagePose p;
  ASSERT_TRUE(sim.stage->getPose(&p));
  expectSamePose(p, smallScene().stage.initial_pose, 0.5e-9, rad2deg(0.5e-6));
  expectSameMatrix(sim.cMf, semFromStageBase(smallScene().sem.working_distance), 0.0);
  expectSameMatrix(sim.sampleInSem(0), sim.cMf * sim.stage->platformPoseAt(0), 0.0);

  // Pose zero puts the sample centre in the focus plane; a move of the stage is seen by the SEM.
  ASSERT_TRUE(sim.stage->move({0, 0, 0, 0, 0, 0}));
  const double W0 = sim.scene.sem.working_distance;
  EXPECT_NEAR(sim.sem->sampleFocusDistance(sim.clock->now()), W0, 1e-15);
  ASSERT_TRUE(sim.stage->move({0, 0, 20e-6, 0, 0, 0}));
  EXPECT_NEAR(sim.sem->sampleFocusDistance(sim.clock->now()), W0 - 20e-6, 1e-15);

  // A frame takes the SEM's frame time on the shared clock, and the stage moves during it (z goes down at
  // 10 um/s once the 1 ms ramp is over).
  const double t_cmd = sim.clock->now(), v = 10e-6, ta = v / sim.stage->limits().max_linear_acceleration;
  ASSERT_TRUE(sim.stage->setVelocity(twist(0, 0, -v, 0, 0, 0), TwistFrame::kBase));
  auto z = [&](double t) { return 20e-6 - v * (t - t_cmd - ta / 2); };
  sim.clock->advance(0.01);
  Frame frame;
  const double t0 = sim.clock->now();
  ASSERT_TRUE(sim.sem->acquire(&frame));
  EXPECT_GT(sim.sem->frameTime(), 0);
  EXPECT_NEAR(frame.timestamp - t0, sim.sem->frameTime(), 1e-12);
  EXPECT_NEAR(frame.scan_start, t0, 1e-12);
  EXPECT_NEAR(sim.sem->sampleFocusDistance(frame.timestamp), W0 - z(frame.timestamp), 1e-15);
  // The scan's past is still known to the SEM's ground truth.
  const double t_mid = 0.5 * (t0 + frame.timestamp);
  EXPECT_NEAR(sim.sem->sampleFocusDistance(t_mid), W0 - z(t_mid), 1e-15);
  EXPECT_EQ(frame.image.getWidth(), 96u);
  EXPECT_EQ(frame.image.getHeight(), 64u);
}

TEST(Simulation, StageOptionsCanWidenTheTravel) {
  // A calibration view turned 30 deg about z: beyond the SmarPod, within a rotation stage's travel.
  const StagePose view{0, 0, 0, 2, -3, 30};
  Simulation smarpod = makeSimulation(smallScene(), noiseTexture());
  EXPECT_EQ(smarpod.stage->move(view).code(), StatusCode::kPoseUnreachable);
  SimulatedStageOptions o;
  o.limits.min.rz_deg = -45;
  o.limits.max.rz_deg = 45;
  o.initial_pose = {1, 1, 1, 1, 1, 1};  // replaced by the scene's initial pose
  Simulation wide = makeSimulation(smallScene(), noiseTexture(), o);
  StagePose p;
  ASSERT_TRUE(wide.stage->getPose(&p));
  expectSamePose(p, smallScene().stage.initial_pose, 0.5e-9, rad2deg(0.5e-6));
  ASSERT_TRUE(wide.stage->move(view));
  ASSERT_TRUE(wide.stage->getPose(&p));
  EXPECT_NEAR(p.rz_deg, onGridDeg(30), 1e-12);
}

TEST(Simulation, BadSceneInputsGiveOneLineErrors) {
  Scene scene = smallScene();
  scene.path = "bad.yaml";
  scene.stage.initial_pose.z = 4e-3;  // beyond the 3 mm travel
  try {
    makeSimulation(scene, noiseTexture());
    FAIL() << "an initial pose outside the travel must be refused";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("bad.yaml"), std::string::npos) << what;
    EXPECT_NE(what.find("stage.initial_pose"), std::string::npos) << what;
    EXPECT_EQ(what.find('\n'), std::string::npos) << what;
  }
  scene = smallScene();
  scene.sample.texture = "/nonexistent/texture.png";
  EXPECT_THROW(makeSimulation(scene), Error);
}

}  // namespace
}  // namespace semvs
