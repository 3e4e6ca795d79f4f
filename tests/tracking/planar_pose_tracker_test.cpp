// The 6-DoF planar tracker on noise-free renders of the simulated SEM at known poses: a 5-deg tilted gold
// sample moved in x, y and turned about each axis recovers the pose the renderer used.
#include "semvs/tracking/planar_pose_tracker.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>
#include <visp3/core/vpRxyzVector.h>

#include <cmath>
#include <cstdio>

namespace semvs {
namespace {

constexpr double kDeg = M_PI / 180;

struct PoseError {
  double x = 0, y = 0, rx_deg = 0, ry_deg = 0, rz_deg = 0;
};

// The estimate against the truth: the sample origin's x, y in the SEM frame (z is not seen), and the
// rotation R_est R_true^T as rxyz.
PoseError errorOf(const vpHomogeneousMatrix& est, const vpHomogeneousMatrix& truth) {
  const vpRxyzVector r(est.getRotationMatrix() * truth.getRotationMatrix().inverse());
  return {est[0][3] - truth[0][3], est[1][3] - truth[1][3], r[0] / kDeg, r[1] / kDeg, r[2] / kDeg};
}

// The sample at cMs moved by (dx, dy) metres in the SEM frame and turned by rxyz (deg) about its origin.
vpHomogeneousMatrix moved(const vpHomogeneousMatrix& cMs, double dx, double dy, double rx, double ry,
                          double rz) {
  vpHomogeneousMatrix turn;
  turn.buildFrom(vpTranslationVector(0, 0, 0),
                 vpRotationMatrix(vpRxyzVector(rx * kDeg, ry * kDeg, rz * kDeg)));
  vpHomogeneousMatrix M = cMs;
  const vpRotationMatrix R = turn.getRotationMatrix() * cMs.getRotationMatrix();
  M.insert(R);
  M[0][3] += dx;
  M[1][3] += dy;
  return M;
}

cv::Mat render8(const SimulatedSem& sem, const vpHomogeneousMatrix& cMs) {
  cv::Mat f, u8;
  sem.renderNoiseFree(cMs, &f);
  f.convertTo(u8, CV_8U);
  return u8;
}

struct Rig {
  Simulation sim;
  vpHomogeneousMatrix cMs0;
  // Half the field each way: the tilts show as a stretch and a shear, which grow with the template's extent.
  cv::Rect rect{256, 192, 512, 384};
};

Rig makeRig() {
  Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  scene.sem.noise_scale = 0;
  scene.stage.initial_pose = scene.stage.desired_pose;  // tilted 5 deg about x
  Rig rig{makeSimulation(scene), {}};
  rig.cMs0 = rig.sim.sampleInSem(0);
  return rig;
}

PoseError trackOnce(const Rig& rig, const vpHomogeneousMatrix& cMs1, PlanarPoseResult* out = nullptr) {
  PlanarPoseTrackerOptions o;
  o.scan_motion = false;  // one pose per render
  PlanarPoseTracker tracker(rig.sim.sem->parallelCamera(), o);
  tracker.initialize(render8(*rig.sim.sem, rig.cMs0), 0, 0.1, rig.rect, rig.cMs0);
  tracker.track(render8(*rig.sim.sem, cMs1), 1, 1.1);
  tracker.finish();
  PlanarPoseResult r;
  EXPECT_TRUE(tracker.popFinal(&r));
  EXPECT_TRUE(r.final);
  if (out) *out = r;
  EXPECT_TRUE(r.ok()) << r.summary();
  return errorOf(r.cMo, cMs1);
}

// Noise-free renders: what is left is the renderer's sampling of a texture finer than the pixel (0.01 deg
// rx, ry at most measured), not the tracker's.
TEST(PlanarPoseTracker, RecoversATranslationAndTurnOfATiltedSampleWithin1nmAnd0p02deg) {
  const Rig rig = makeRig();
  struct Case {
    double dx, dy, rx, ry, rz;
  };
  for (const Case c : {Case{1.3e-6, -0.7e-6, 0, 0, 0}, Case{0, 0, 0, 0, 0.8}, Case{0.4e-6, 0.2e-6, 0.3, 0, 0},
                       Case{0, 0, 0, -0.4, 0}, Case{-1e-6, 0.5e-6, 0.25, 0.3, -0.6}}) {
    PlanarPoseResult r;
    const PoseError e = trackOnce(rig, moved(rig.cMs0, c.dx, c.dy, c.rx, c.ry, c.rz), &r);
    std::printf("case %g %g %g %g %g: error x %.2f nm y %.2f nm rx %.4f ry %.4f rz %.5f deg, %d steps\n",
                c.dx * 1e6, c.dy * 1e6, c.rx, c.ry, c.rz, e.x * 1e9, e.y * 1e9, e.rx_deg, e.ry_deg, e.rz_deg,
                r.iterations);
    EXPECT_LT(std::abs(e.x), 1e-9);
    EXPECT_LT(std::abs(e.y), 1e-9);
    EXPECT_LT(std::abs(e.rx_deg), 0.02);
    EXPECT_LT(std::abs(e.ry_deg), 0.02);
    EXPECT_LT(std::abs(e.rz_deg), 0.0005);
    EXPECT_LE(r.iterations, 12);  // both solves
  }
}

TEST(PlanarPoseTracker, SetDepthMovesOnlyZAndGivesItsVariance) {
  const Rig rig = makeRig();
  PlanarPoseTrackerOptions o;
  o.scan_motion = false;
  PlanarPoseTracker tracker(rig.sim.sem->parallelCamera(), o);
  tracker.initialize(render8(*rig.sim.sem, rig.cMs0), 0, 0.1, rig.rect, rig.cMs0);
  const double z = rig.cMs0[2][3] + 7e-6;
  tracker.setDepth(z, 0.5e-6);
  const vpHomogeneousMatrix truth = moved(rig.cMs0, 0.3e-6, 0, 0, 0, 0.2);
  tracker.track(render8(*rig.sim.sem, truth), 1, 1.1);
  tracker.finish();
  PlanarPoseResult r;
  ASSERT_TRUE(tracker.popFinal(&r));
  ASSERT_TRUE(r.ok()) << r.summary();
  // The template centre's sample point sits at the given depth.
  const Eigen::Vector2d c0 = tracker.rigidTracker().templateCentre();
  (void)c0;
  EXPECT_TRUE(r.depth_given);
  EXPECT_NEAR(r.covariance(2, 2), 0.25e-12, 1e-18);
  const PoseError e = errorOf(r.cMo, truth);
  EXPECT_LT(std::abs(e.x), 2e-9);
  EXPECT_LT(std::abs(e.rz_deg), 0.001);
  // z moved by about the 7 um asked (the tilt puts the centre's point a little off the origin's depth).
  EXPECT_NEAR(r.cMo[2][3] - truth[2][3], 7e-6, 0.5e-6);
}

TEST(PlanarPoseTracker, RefusesAFrameOfAnotherSizeAndBadOptions) {
  const Rig rig = makeRig();
  PlanarPoseTracker tracker(rig.sim.sem->parallelCamera());
  EXPECT_THROW(tracker.initialize(cv::Mat(100, 100, CV_8U, cv::Scalar(0)), 0, 0.1, rig.rect, rig.cMs0),
               Error);
  PlanarPoseTrackerOptions o;
  o.max_iterations = 0;
  EXPECT_THROW(PlanarPoseTracker(rig.sim.sem->parallelCamera(), o), Error);
  const cv::Mat first = render8(*rig.sim.sem, rig.cMs0);
  EXPECT_THROW(tracker.initialize(first, NAN, 0.1, rig.rect, rig.cMs0), Error);
  tracker.initialize(first, 0, 0.1, rig.rect, rig.cMs0);
  EXPECT_THROW(tracker.track(first, NAN, 1.1), Error);
  EXPECT_THROW(tracker.track(first, 1.1, 1.0), Error);  // the scan ends before it starts
  EXPECT_THROW(tracker.track(first, -1, -0.9), Error);  // before the first frame
}

// A first frame with nothing of the sample in it (blank, another sample) runs the fit to its last step:
// it is reported lost, not "not converged", and the next good frame is tracked.
TEST(PlanarPoseTracker, AFirstFrameWithoutTheSampleIsLostAndTheNextGoodOneTracked) {
  const Rig rig = makeRig();
  PlanarPoseTrackerOptions o;
  o.scan_motion = false;
  PlanarPoseTracker tracker(rig.sim.sem->parallelCamera(), o);
  tracker.initialize(render8(*rig.sim.sem, rig.cMs0), 0, 0.1, rig.rect, rig.cMs0);
  const cv::Mat blank(rig.sim.sem->height(), rig.sim.sem->width(), CV_8U, cv::Scalar(0));
  EXPECT_FALSE(tracker.track(blank, 1, 1.1).ok());
  const vpHomogeneousMatrix truth = moved(rig.cMs0, 0.3e-6, 0, 0, 0, 0.2);
  const PlanarPoseResult r = tracker.track(render8(*rig.sim.sem, truth), 2, 2.1);
  ASSERT_TRUE(r.ok()) << r.summary();
  EXPECT_LT(std::abs(errorOf(r.cMo, truth).x), 1e-9);
}

// An untilted sample shows no rx, ry: they are held (and said so), x, y, rz solved, the covariance finite.
TEST(PlanarPoseTracker, AnUntiltedSampleHoldsItsTiltsAndSolvesXYRz) {
  Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  scene.sem.noise_scale = 0;
  scene.stage.initial_pose = StagePose{0, 0, 0, 0, 0, 0};
  Rig rig{makeSimulation(scene), {}};
  rig.cMs0 = rig.sim.sampleInSem(0);
  PlanarPoseResult r;
  const PoseError e = trackOnce(rig, moved(rig.cMs0, 0.5e-6, -0.3e-6, 0, 0, 0.3), &r);
  EXPECT_TRUE(r.tilts_held);
  EXPECT_LT(std::abs(e.x), 1e-9);
  EXPECT_LT(std::abs(e.y), 1e-9);
  EXPECT_LT(std::abs(e.rz_deg), 0.0005);
  for (int i = 0; i < 6; ++i) EXPECT_TRUE(std::isfinite(r.covariance(i, i)) && r.covariance(i, i) >= 0);
}

}  // namespace
}  // namespace semvs
