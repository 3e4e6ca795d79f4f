// The static searches' scan speed from the sample (focus_probe.hpp): a faint sample is searched at a slower
// scan, gold keeps the microscope's speed, the microscope's own speed is set back at the end, and a device
// that cannot change its speed, or does not say what a speed costs, keeps its own. On the simulated SEM.
#include "semvs/autofocus/fit_autofocus.hpp"
#include "semvs/devices/forwarding_microscope.hpp"
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/features/noise_estimate.hpp"
#include "sim_fixture.hpp"
#include "static_methods.hpp"
#include "texture_bank.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <cmath>

namespace semvs {
namespace {

Simulation bankSimulation(const std::string& texture, double magnification = 1000) {
  Scene scene = test::withBankTexture(test::autofocusScene(magnification, {}, 5), texture);
  const test::BankTexture& t = test::bankTexture(texture);
  return makeSimulation(scene, loadRasterTexture(t.path, t.pixel_size));
}

double errorDof(Simulation& sim) {
  return (sim.sem->workingDistance() - sim.sem->sampleFocusDistance(sim.clock->now())) /
         sim.scene.sem.depthOfField();
}

AutofocusResult fitFrom(Simulation& sim, double start_dof, Microscope* microscope = nullptr,
                        bool adapt = true) {
  const double dof = sim.scene.sem.depthOfField();
  EXPECT_TRUE(sim.sem->setWorkingDistance(sim.sem->sampleFocusDistance(0) + start_dof * dof));
  FitOptions o;
  o.scale.depth_of_field = dof;
  o.probe.adapt_scan_speed = adapt;
  return fitAutofocus(microscope ? *microscope : *sim.sem, o);
}

// Where the choice is made (noise above 90 % of the variance) the single-frame estimate is the noise; on a
// quiet frame of a sharp sample the texture's pixel-scale detail reads as noise (gold in focus at speed 8:
// 6.9 against 5.1 grey levels), which moves the share nowhere near the threshold.
double pairNoise(Simulation& sim, Frame* a) {
  Frame b;
  EXPECT_TRUE(sim.sem->acquire(a));
  EXPECT_TRUE(sim.sem->acquire(&b));
  cv::Mat d;
  cv::subtract(asMat(a->image), asMat(b.image), d, cv::noArray(), CV_32F);
  return std::sqrt(d.dot(d) / (2.0 * static_cast<double>(d.total())));
}

TEST(StaticScanSpeed, FrameNoiseFromOneFrameAgreesWithTwoFramesDifferenceWithinThreePercentAtSpeed2) {
  for (const char* texture : {"gold", "low_contrast", "sparse", "smooth_regions"}) {
    Simulation sim = bankSimulation(texture);
    Frame a;
    const double pair = pairNoise(sim, &a);
    EXPECT_NEAR(frameNoiseStdSingle(asMat(a.image)) / pair, 1.0, 0.03) << texture;
  }
  Simulation sim = bankSimulation("low_contrast");
  ASSERT_TRUE(sim.sem->setScanSpeed(8));
  Frame a;
  const double pair = pairNoise(sim, &a);
  EXPECT_NEAR(frameNoiseStdSingle(asMat(a.image)) / pair, 1.0, 0.03) << "low contrast at speed 8";
}

TEST(StaticScanSpeed, OnAQuietFrameOfGoldInFocusTheOverestimateLeavesTheShareFarBelowTheThreshold) {
  Simulation sim = bankSimulation("gold");
  ASSERT_TRUE(sim.sem->setScanSpeed(8));
  Frame a;
  const double pair = pairNoise(sim, &a);
  const double single = frameNoiseStdSingle(asMat(a.image));
  EXPECT_GT(single, pair);  // the texture's detail read as noise
  cv::Scalar mean, sd;
  cv::meanStdDev(asMat(a.image), mean, sd);
  EXPECT_LT(single * single / (sd[0] * sd[0]), 0.1);
}

TEST(StaticScanSpeed, ALowContrastSampleIsSearchedSlowerWithinDofOver4AndTheSpeedIsSetBack) {
  Simulation sim = bankSimulation("low_contrast");
  const AutofocusResult r = fitFrom(sim, -4.1);
  EXPECT_GT(r.noise_share, 0.9);
  EXPECT_GE(r.scan_speed, 7) << r.summary();
  EXPECT_EQ(r.initial_scan_speed, 2);
  EXPECT_EQ(sim.sem->scanSpeed(), 2);
  EXPECT_LE(r.frames_used, 12);
  // The first frame, scanned at the microscope's speed, counts but is not in the search's trace.
  EXPECT_EQ(static_cast<int>(r.trace.size()), r.frames_used - 1);
  EXPECT_LE(std::abs(errorDof(sim)), 0.25) << r.summary();
}

TEST(StaticScanSpeed, GoldKeepsTheMicroscopesSpeedAndEveryFrameIsAMeasurement) {
  Simulation sim = bankSimulation("gold");
  const AutofocusResult r = fitFrom(sim, 2.3);
  EXPECT_LT(r.noise_share, 0.9);
  EXPECT_EQ(r.scan_speed, 2);
  EXPECT_EQ(static_cast<int>(r.trace.size()), r.frames_used);
}

TEST(StaticScanSpeed, WithTheChoiceOffALowContrastSampleIsSearchedAtTheMicroscopesSpeed) {
  Simulation sim = bankSimulation("low_contrast");
  const AutofocusResult r = fitFrom(sim, -4.1, nullptr, false);
  EXPECT_EQ(r.scan_speed, 2);
  EXPECT_EQ(static_cast<int>(r.trace.size()), r.frames_used);
}

// A device that answers kNotSupported to a speed change.
class FixedSpeed : public ForwardingMicroscope {
 public:
  using ForwardingMicroscope::ForwardingMicroscope;
  Status setScanSpeed(int) override { return Status(StatusCode::kNotSupported, "fixed scan speed"); }
};
// A device whose frame time does not depend on its speed (it does not tell what a slower scan costs).
class FlatFrameTime : public ForwardingMicroscope {
 public:
  using ForwardingMicroscope::ForwardingMicroscope;
  double frameTime() const override { return 0.5; }
};

TEST(StaticScanSpeed, ADeviceThatCannotChangeItsSpeedKeepsItAndLosesNoFrame) {
  Simulation sim = bankSimulation("low_contrast");
  FixedSpeed fixed(*sim.sem);
  const AutofocusResult r = fitFrom(sim, -4.1, &fixed);
  EXPECT_TRUE(r.status.isOk()) << r.summary();
  EXPECT_EQ(r.scan_speed, 2);
  EXPECT_EQ(static_cast<int>(r.trace.size()), r.frames_used);
}

TEST(StaticScanSpeed, ADeviceWhoseFrameTimeDoesNotGrowKeepsItsSpeed) {
  Simulation sim = bankSimulation("low_contrast");
  FlatFrameTime flat(*sim.sem);
  const AutofocusResult r = fitFrom(sim, -4.1, &flat);
  EXPECT_TRUE(r.status.isOk()) << r.summary();
  EXPECT_EQ(r.scan_speed, 2);
  EXPECT_EQ(sim.sem->scanSpeed(), 2);
}

// A field without texture: the frames' log-sharpness spans less than 6 x its predicted noise, so no search
// claims a focus; the start is set back. Gold's runs keep their verdict.
TEST(StaticFocusSignal, AUniformFieldEndsNoFocusSignalWithTheStartSetBackForEverySearch) {
  for (const char* name : {"fit", "servo", "golden"}) {
    Scene scene = test::autofocusScene(1000, {}, 3);
    Simulation sim =
        makeSimulation(scene, makeRasterTexture(cv::Mat(256, 256, CV_8UC1, cv::Scalar(128)), 240e-9));
    const double dof = sim.scene.sem.depthOfField();
    const double start = sim.sem->sampleFocusDistance(0) + 2 * dof;
    ASSERT_TRUE(sim.sem->setWorkingDistance(start));
    const std::string n = name;
    const AutofocusResult r = n == "fit"     ? test::fit(*sim.sem, dof)
                              : n == "servo" ? test::servo(*sim.sem, dof)
                                             : test::golden(*sim.sem, dof);
    EXPECT_EQ(r.stop, AutofocusStop::kNoFocusSignal) << name << ": " << r.summary();
    EXPECT_FALSE(r.converged) << name;
    EXPECT_DOUBLE_EQ(sim.sem->workingDistance(), start) << name;
  }
}

TEST(StaticFocusSignal, GoldsSearchStillConvergesWithinDofOver4) {
  Simulation sim = bankSimulation("gold");
  const AutofocusResult r = fitFrom(sim, 2.3);
  EXPECT_TRUE(r.converged) << r.summary();
  EXPECT_LE(std::abs(errorDof(sim)), 0.25);
}

TEST(StaticScanSpeed, OptionsOutsideTheirRangesAreRefusedNamingTheField) {
  FocusProbeOptions o;
  o.max_noise_share = 1.5;
  EXPECT_THROW(o.validate(), Error);
  o = FocusProbeOptions();
  o.target_noise_share = 0.95;  // above max_noise_share
  EXPECT_THROW(o.validate(), Error);
  o = FocusProbeOptions();
  o.slowest_scan_speed = 9;
  EXPECT_THROW(o.validate(), Error);
  o = FocusProbeOptions();
  o.min_signal_sigmas = -1;
  EXPECT_THROW(o.validate(), Error);
}

}  // namespace
}  // namespace semvs
