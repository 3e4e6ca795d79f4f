// Coarse registration on simulated SEM images of the default scene's sample: known in-plane rotations and
// shifts of the sample, as far as the servo's test starts go (+-30 um, +-10 deg, with tilt and defocus
// changes).
#include "semvs/control/coarse_registration.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

namespace semvs {
namespace {

TEST(CoarseRegistration, RecoversInPlaneRotationAndShift) {
  const Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  Simulation sim = makeSimulation(scene);
  const double px = scene.sem.pxPerMetre();
  const double u0 = sim.sem->u0(), v0 = sim.sem->v0();
  // Desired: the sample tilted 5 deg about x (the default scene's desired pose).
  const vpHomogeneousMatrix cMs_d = sim.cMf * vpHomogeneousMatrix(0, 0, 0, vpMath::rad(5), 0, 0);
  cv::Mat desired;
  sim.sem->renderNoiseFree(cMs_d, &desired);
  struct Case {
    double tx, ty, angle_deg;
  };
  for (const Case c : {Case{0, 0, 0}, Case{12e-6, -8e-6, 4}, Case{-28e-6, 25e-6, -9.5},
                       Case{29e-6, 29e-6, 9.8}, Case{-20e-6, -29e-6, 6}, Case{5e-6, 0, -10}}) {
    // The current view: the desired sample moved in the SEM frame by a rotation about the beam axis and a
    // shift, so that mapping current -> desired is the inverse motion.
    vpHomogeneousMatrix D;
    D.buildFrom(c.tx, c.ty, 0, 0, 0, vpMath::rad(c.angle_deg));
    cv::Mat current;
    sim.sem->renderNoiseFree(D * cMs_d, &current);
    const CoarseRegistration r = registerCoarse(current, desired, u0, v0);
    // Expected: p_d = R(-a) (p_c - t) about the axis: angle -a, shift -R(-a) t.
    const double a = -vpMath::rad(c.angle_deg);
    const double eu = -(std::cos(a) * c.tx - std::sin(a) * c.ty) * px;
    const double ev = -(std::sin(a) * c.tx + std::cos(a) * c.ty) * px;
    SCOPED_TRACE(testing::Message() << c.tx << " " << c.ty << " " << c.angle_deg);
    std::printf("case %g %g %g: angle %.3f (exp %.3f) du %.2f (exp %.2f) dv %.2f (exp %.2f) response %.3f\n",
                c.tx, c.ty, c.angle_deg, vpMath::deg(r.angle_rad), vpMath::deg(a), r.du, eu, r.dv, ev,
                r.response);
    EXPECT_NEAR(vpMath::deg(r.angle_rad), vpMath::deg(a), 0.3);
    EXPECT_NEAR(r.du, eu, 3.0);
    EXPECT_NEAR(r.dv, ev, 3.0);
    EXPECT_GT(r.response, 0.3);
  }
}

TEST(CoarseRegistration, UnrelatedImagesGiveALowPeak) {
  const Scene scene = loadScene(test::dataPath("scenes/default.yaml"));
  Simulation sim = makeSimulation(scene);
  cv::Mat a, b;
  sim.sem->renderNoiseFree(sim.cMf, &a);
  // Turned by 90 deg, far outside the searched +-12 deg: the same kind of texture, but no match.
  sim.sem->renderNoiseFree(vpHomogeneousMatrix(0, 0, 0, 0, 0, vpMath::rad(90)) * sim.cMf, &b);
  EXPECT_LT(registerCoarse(a, b, sim.sem->u0(), sim.sem->v0()).response, 0.15);
}

TEST(CoarseRegistration, OptionsAreChecked) {
  CoarseRegistrationOptions o;
  o.angle_step_deg = 0;
  EXPECT_THROW(o.validate(), Error);
  o = {};
  o.level = 9;
  EXPECT_THROW(o.validate(), Error);
  EXPECT_THROW(registerCoarse(cv::Mat(10, 10, CV_8U), cv::Mat(12, 10, CV_8U), 5, 5), Error);
}

}  // namespace
}  // namespace semvs
