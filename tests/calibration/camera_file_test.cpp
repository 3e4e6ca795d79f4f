// loadCameraModel: ViSP's own files, calib.yaml and the ViSP XML that semvs-calibrate writes read back, the
// requested image size, and every bad file refused in one line naming it.
#include "semvs/calibration/camera_file.hpp"
#include "semvs/core/status.hpp"
#include "semvs/io/usage_error.hpp"
#include "test_support.hpp"

#include <visp3/core/vpMeterPixelConversion.h>
#include <visp3/core/vpXmlParserCamera.h>
#include <visp3/mbt/vpMbtXmlGenericParser.h>

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <regex>

namespace semvs {
namespace {

const std::string kCubeXml = "/usr/share/visp-images-data/ViSP-images/mbt/cube.xml";

CalibrationResult result(CameraModelKind kind, const Distortion& d, double px, double py) {
  CalibrationResult r;
  r.model = kind;
  r.distortion_model = d.isZero()                                ? DistortionModel::kNone
                       : (d.skew == 0 && d.s1 == 0 && d.s2 == 0) ? DistortionModel::kRadial
                                                                 : DistortionModel::kFull;
  r.width = 1024, r.height = 768;
  r.px = px, r.py = py, r.u0 = 517.25, r.v0 = 380.5;
  r.distortion = d;
  r.rms_px = 0.15;
  return r;
}

void expectModel(const CameraModel& m, const CalibrationResult& r, double rel = 0) {
  EXPECT_EQ(m.kind, r.model);
  EXPECT_EQ(m.width, r.width);
  EXPECT_EQ(m.height, r.height);
  EXPECT_NEAR(m.px, r.px, rel * r.px);
  EXPECT_NEAR(m.py, r.py, rel * r.py);
  EXPECT_NEAR(m.u0, r.u0, rel * r.u0);
  EXPECT_NEAR(m.v0, r.v0, rel * r.v0);
  for (int i = 0; i < Distortion::kNumParameters; ++i)
    EXPECT_NEAR(m.distortion.toVector()[i], r.distortion.toVector()[i],
                rel * std::abs(r.distortion.toVector()[i]))
        << Distortion::parameterName(i);
}

class CameraFile : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = test::scratchDirectory("CameraFile"); }
  std::string write(const std::string& name, const std::string& text) const {
    test::writeFile(dir_ + "/" + name, text);
    return dir_ + "/" + name;
  }
  std::string yaml(const CalibrationResult& r) const {
    const std::string path = dir_ + "/calib.yaml";
    saveCalibrationYaml(CalibrationFile::from(r), path);
    return path;
  }
  // The message of loading `path`, which must be one line naming the file.
  std::string refusal(const std::string& path, const CameraFileOptions& o = {}) const {
    const std::string e = test::errorOf([&] { loadCameraModel(path, o); });
    EXPECT_FALSE(e.empty()) << path << " was accepted";
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
    EXPECT_EQ(e.rfind(path + ": ", 0), 0u) << e;
    return e;
  }
  std::string dir_;
};

// cube.xml is a model-based tracker configuration, not vpXmlParserCamera's format (its parser refuses it);
// its <camera> block is what ViSP's tracker reads, with vpMbtXmlGenericParser.
TEST_F(CameraFile, VispCubeXmlLoadsWithTheValuesVispReads) {
  vpXmlParserCamera camera_parser;
  vpCameraParameters ignored;
  EXPECT_NE(
      camera_parser.parse(ignored, kCubeXml, "semvs", vpCameraParameters::perspectiveProjWithoutDistortion),
      vpXmlParserCamera::SEQUENCE_OK);
  vpMbtXmlGenericParser tracker_parser(vpMbtXmlGenericParser::EDGE_PARSER);
  tracker_parser.setVerbose(false);
  tracker_parser.parse(kCubeXml);
  vpCameraParameters cam;
  tracker_parser.getCameraParameters(cam);

  CameraFileOptions o;
  o.width = 640, o.height = 480;
  const CameraModel m = loadCameraModel(kCubeXml, o);
  EXPECT_EQ(m.kind, CameraModelKind::kPerspective);
  EXPECT_EQ(m.px, cam.get_px());
  EXPECT_EQ(m.py, cam.get_py());
  EXPECT_EQ(m.u0, cam.get_u0());
  EXPECT_EQ(m.v0, cam.get_v0());
  EXPECT_EQ(m.px, 547.7367575);  // the file's digits
  EXPECT_TRUE(m.distortion.isZero());
  EXPECT_EQ(m.width, 640u);
  EXPECT_EQ(m.height, 480u);
}

TEST_F(CameraFile, VispTrackerConfigWithoutImageSizeAsksForIt) {
  EXPECT_NE(refusal(kCubeXml).find("gives no image size"), std::string::npos);
}

TEST_F(CameraFile, CalibYamlRoundTripsParallelWithDistortion) {
  const CalibrationResult r =
      result(CameraModelKind::kParallel, Distortion{-3e-10, 0.004, 2e-7, -1e-7}, 8.9706e6, 8.9702e6);
  expectModel(loadCameraModel(yaml(r)), r);
}

TEST_F(CameraFile, CalibYamlRoundTripsPerspectiveWithDistortion) {
  const CalibrationResult r =
      result(CameraModelKind::kPerspective, Distortion{-2e-8, 0, 0, 0}, 2203.5, 2199.25);
  expectModel(loadCameraModel(yaml(r)), r);
}

TEST_F(CameraFile, CalibYamlForAnotherImageSizeIsRefused) {
  CameraFileOptions o;
  o.width = 640, o.height = 480;
  const std::string path = yaml(result(CameraModelKind::kParallel, {}, 8.97e6, 8.97e6));
  EXPECT_NE(refusal(path, o).find("image_size is 1024x768, expected 640x480"), std::string::npos);
}

// loadParallelCamera: the parallel model back as loadCameraModel reads it; a perspective one is a usage error
// (the tools exit 2) naming the file and what needs the parallel model.
TEST_F(CameraFile, ParallelCameraLoadsAndAPerspectiveOneIsAUsageErrorNamingTheFile) {
  const CalibrationResult parallel = result(CameraModelKind::kParallel, {}, 8.97e6, 8.9702e6);
  expectModel(loadParallelCamera(yaml(parallel), "the servo"), parallel);
  const std::string path = yaml(result(CameraModelKind::kPerspective, {}, 2203.5, 2199.25));
  try {
    loadParallelCamera(path, "the servo");
    ADD_FAILURE() << "a perspective camera was accepted";
  } catch (const UsageError& e) {
    EXPECT_EQ(
        std::string(e.what()),
        path + ": a perspective camera; the servo needs the parallel model (an SEM at about 500x and above)");
  }
}

TEST_F(CameraFile, VispXmlWrittenBySaveVispCameraXmlReadsBack) {
  // Radial distortion with px == py: ViSP's kud is semvs's k exactly (up to rounding).
  const CalibrationResult r = result(CameraModelKind::kPerspective, Distortion{-2e-8, 0, 0, 0}, 2200, 2200);
  const std::string path = dir_ + "/calib.xml";
  saveVispCameraXml(r, path);
  expectModel(loadCameraModel(path), r, 1e-14);
  CameraFileOptions without;
  without.visp_distortion = false;
  CalibrationResult no_distortion = r;
  no_distortion.distortion = {};
  expectModel(loadCameraModel(path, without), no_distortion, 1e-14);
}

// What the loader reads from kud projects as ViSP projects with kud (vpMeterPixelConversion).
TEST_F(CameraFile, VispKudModelProjectsAsVispMeterPixelConversion) {
  const CalibrationResult r = result(CameraModelKind::kPerspective, Distortion{-2e-8, 0, 0, 0}, 2200, 2200);
  const std::string path = dir_ + "/calib.xml";
  saveVispCameraXml(r, path);
  vpXmlParserCamera parser;
  vpCameraParameters cam;
  ASSERT_EQ(parser.parse(cam, path, "semvs", vpCameraParameters::perspectiveProjWithDistortion),
            vpXmlParserCamera::SEQUENCE_OK);
  ASSERT_NE(cam.get_kud(), 0);
  const CameraModel m = loadCameraModel(path);
  double worst = 0;
  for (double x = -0.25; x <= 0.25; x += 0.05) {
    for (double y = -0.18; y <= 0.18; y += 0.04) {
      double u = 0, v = 0;
      vpMeterPixelConversion::convertPoint(cam, x, y, u, v);
      worst = std::max(worst, (m.project({x, y, 1.0}) - Eigen::Vector2d(u, v)).norm());
    }
  }
  EXPECT_LT(worst, 1e-9);
}

TEST_F(CameraFile, VispXmlOfFullDistortionReadsTheModelWithoutDistortion) {
  // ViSP has no skew or spiral terms: the file holds only the model without distortion.
  CalibrationResult r =
      result(CameraModelKind::kPerspective, Distortion{-2e-8, 0.003, 1e-7, 0}, 2203.5, 2199.25);
  const std::string path = dir_ + "/calib.xml";
  saveVispCameraXml(r, path);
  r.distortion = {};
  expectModel(loadCameraModel(path), r, 1e-14);
}

TEST_F(CameraFile, VispKudFarFromSemvsRadialIsRefused) {
  // px and py 10 % apart and strong distortion: k = kud / ((px + py)/2)^2 is pixels away from ViSP's model.
  const CalibrationResult r = result(CameraModelKind::kPerspective, Distortion{-2e-7, 0, 0, 0}, 2300, 2100);
  const std::string path = dir_ + "/calib.xml";
  saveVispCameraXml(r, path);
  const std::string e = refusal(path);
  EXPECT_NE(e.find("read its model without distortion"), std::string::npos) << e;
  CameraFileOptions without;
  without.visp_distortion = false;
  EXPECT_TRUE(loadCameraModel(path, without).distortion.isZero());
}

TEST_F(CameraFile, VispXmlForAnotherImageSizeIsRefused) {
  const std::string path = dir_ + "/calib.xml";
  saveVispCameraXml(result(CameraModelKind::kPerspective, {}, 2200, 2200), path);
  CameraFileOptions o;
  o.width = 640, o.height = 480;
  EXPECT_NE(refusal(path, o).find("camera 'semvs' is for 1024x768 images, not 640x480"), std::string::npos);
}

TEST_F(CameraFile, VispXmlWithoutTheNamedCameraIsRefused) {
  const std::string path = dir_ + "/calib.xml";
  saveVispCameraXml(result(CameraModelKind::kPerspective, {}, 2200, 2200), path);
  CameraFileOptions o;
  o.camera_name = "sem";
  EXPECT_NE(refusal(path, o).find("expected a ViSP camera file with a camera named 'sem'"),
            std::string::npos);
}

TEST_F(CameraFile, XmlWithoutACameraIsRefused) {
  const std::string path = write("other.xml", "<?xml version=\"1.0\"?>\n<root>\n  <lens>3</lens>\n</root>\n");
  EXPECT_NE(refusal(path).find("expected a ViSP camera file"), std::string::npos);
}

TEST_F(CameraFile, CalibYamlWithAMissingKeyIsRefused) {
  const std::string text = test::readFile(yaml(result(CameraModelKind::kParallel, {}, 8.97e6, 8.97e6)));
  const std::string path = write("no_py.yaml", std::regex_replace(text, std::regex("\npy: [^\n]*"), ""));
  EXPECT_NE(refusal(path).find("missing key py"), std::string::npos);
}

TEST_F(CameraFile, CalibYamlWithAWrongModelNameIsRefused) {
  const std::string text = test::readFile(yaml(result(CameraModelKind::kParallel, {}, 8.97e6, 8.97e6)));
  const std::string path =
      write("fisheye.yaml", std::regex_replace(text, std::regex("model: parallel"), "model: fisheye"));
  EXPECT_NE(refusal(path).find("key model: unknown camera model 'fisheye'"), std::string::npos);
}

TEST_F(CameraFile, CalibYamlWithANonFiniteValueIsRefused) {
  const std::string text = test::readFile(yaml(result(CameraModelKind::kParallel, {}, 8.97e6, 8.97e6)));
  const std::string path =
      write("nan.yaml", std::regex_replace(text, std::regex("\nu0: [^\n]*"), "\nu0: .nan"));
  EXPECT_NE(refusal(path).find("key u0 is not finite"), std::string::npos);
}

TEST_F(CameraFile, VispXmlWithANonFiniteValueIsRefused) {
  const std::string path = dir_ + "/calib.xml";
  saveVispCameraXml(result(CameraModelKind::kPerspective, {}, 2200, 2200), path);
  const std::string text = test::readFile(path);
  write("calib.xml", std::regex_replace(text, std::regex("<px>[^<]*</px>"), "<px>nan</px>"));
  EXPECT_NE(refusal(path).find("px must be a positive finite number"), std::string::npos);
}

TEST_F(CameraFile, OptionsWithHalfAnImageSizeAreRefused) {
  CameraFileOptions o;
  o.width = 640;
  EXPECT_THROW(o.validate(), Error);
}

}  // namespace
}  // namespace semvs
