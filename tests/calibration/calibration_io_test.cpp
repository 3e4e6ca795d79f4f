// calib.yaml round trip and strictness, the ViSP XML, and the report's keys.
#include "semvs/calibration/calibration_io.hpp"
#include "semvs/core/status.hpp"
#include "synthetic_views.hpp"
#include "test_support.hpp"

#include <visp3/core/vpXmlParserCamera.h>

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

namespace semvs {
namespace {

CalibrationResult perspectiveResult(DistortionModel d) {
  test::SyntheticOptions so;
  so.parallel = false;
  so.px = so.py = 0.00895e6 * 50 * 0.02;
  so.fill = 0.8;
  so.distortion.k = d == DistortionModel::kNone ? 0.0 : -2e-8;
  const test::SyntheticSet set = test::makeSyntheticSet(so);
  CalibrationOptions o;
  o.model = CameraModelKind::kPerspective;
  o.distortion = d;
  return calibrate(set.problem, o);
}

TEST(CalibrationYaml, RoundTrip) {
  const std::string dir = test::scratchDirectory("calibration_yaml");
  const CalibrationResult r = perspectiveResult(DistortionModel::kRadial);
  CalibrationFile f = CalibrationFile::from(r, 50);
  f.visp_xml = "calib.xml";
  saveCalibrationYaml(f, dir + "/calib.yaml");
  const CalibrationFile g = loadCalibrationYaml(dir + "/calib.yaml");
  EXPECT_EQ(g.model, CameraModelKind::kPerspective);
  EXPECT_EQ(g.distortion_model, DistortionModel::kRadial);
  EXPECT_EQ(g.width, 1024u);
  EXPECT_EQ(g.height, 768u);
  EXPECT_DOUBLE_EQ(g.px, r.px);
  EXPECT_DOUBLE_EQ(g.py, r.py);
  EXPECT_DOUBLE_EQ(g.u0, r.u0);
  EXPECT_DOUBLE_EQ(g.v0, r.v0);
  EXPECT_DOUBLE_EQ(g.distortion.k, r.distortion.k);
  EXPECT_DOUBLE_EQ(g.magnification, 50);
  EXPECT_EQ(g.visp_xml, "calib.xml");
}

TEST(CalibrationYaml, RefusesBadFiles) {
  const std::string dir = test::scratchDirectory("calibration_yaml_bad");
  const std::string good =
      "model: parallel\nimage_size: [1024, 768]\npx: 1e7\npy: 1e7\nu0: 511.5\nv0: 383.5\n"
      "distortion: {model: none, k: 0, skew: 0, s1: 0, s2: 0}\nrms_px: 0.1\n";
  std::ofstream(dir + "/good.yaml") << good;
  EXPECT_NO_THROW(loadCalibrationYaml(dir + "/good.yaml"));
  const std::pair<std::string, std::string> cases[] = {
      {"px: 1e7\n", "px: .nan\n"},
      {"rms_px: 0.1\n", ""},
      {"model: parallel\n", "model: fisheye\n"},
      {"rms_px: 0.1\n", "rms_px: 0.1\ncolour: red\n"},
  };
  for (const auto& [from, to] : cases) {
    std::string text = good;
    text.replace(text.find(from), from.size(), to);
    std::ofstream(dir + "/bad.yaml") << text;
    EXPECT_THROW(loadCalibrationYaml(dir + "/bad.yaml"), Error) << text;
  }
  EXPECT_THROW(loadCalibrationYaml(dir + "/missing.yaml"), Error);
}

TEST(VispXml, LoadsBothModelsForRadialDistortion) {
  const std::string dir = test::scratchDirectory("calibration_xml");
  const CalibrationResult r = perspectiveResult(DistortionModel::kRadial);
  saveVispCameraXml(r, dir + "/calib.xml");
  saveVispCameraXml(r, dir + "/calib.xml");  // replacing an existing file works (and stays one camera)
  vpXmlParserCamera parser;
  vpCameraParameters a, b;
  ASSERT_EQ(parser.parse(a, dir + "/calib.xml", "semvs", vpCameraParameters::perspectiveProjWithoutDistortion,
                         1024, 768),
            vpXmlParserCamera::SEQUENCE_OK);
  EXPECT_DOUBLE_EQ(a.get_px(), r.px);
  EXPECT_DOUBLE_EQ(a.get_v0(), r.v0);
  ASSERT_EQ(parser.parse(b, dir + "/calib.xml", "semvs", vpCameraParameters::perspectiveProjWithDistortion,
                         1024, 768),
            vpXmlParserCamera::SEQUENCE_OK);
  const vpCameraParameters expected = r.perspective().toVispWithDistortion();
  EXPECT_DOUBLE_EQ(b.get_kud(), expected.get_kud());
  EXPECT_LT(b.get_kud(), 0);
}

TEST(VispXml, RefusesTheParallelModel) {
  test::SyntheticOptions so;
  const CalibrationResult r = calibrate(test::makeSyntheticSet(so).problem, CalibrationOptions{});
  EXPECT_THROW(saveVispCameraXml(r, test::scratchDirectory("calibration_xml_par") + "/c.xml"), Error);
}

// The keys report.json must have (docs/calibration.md); the name is kept so that the ctest name stays.
TEST(Report, HasTheIssueKeys) {
  test::SyntheticOptions so;
  test::SyntheticSet set = test::makeSyntheticSet(so);
  set.problem.views[3].used = false;
  set.problem.views[3].reason = "pattern not found";
  CalibrationOptions o;
  o.distortion = DistortionModel::kFull;
  const ModelComparison c = compareModels(set.problem, o);
  const nlohmann::json j = nlohmann::json::parse(calibrationReportJson(c.chosenResult(), &c, 1000));
  for (const char* k : {"model", "px", "py", "u0", "v0", "distortion", "rms_px", "views", "std",
                        "model_comparison", "px_over_M", "py_over_M"})
    EXPECT_TRUE(j.contains(k)) << k;
  EXPECT_EQ(j["model"], "parallel");
  EXPECT_TRUE(j["u0"].is_null());  // the parallel model has no principal point of its own
  EXPECT_NEAR(j["px_over_M"].get<double>(), so.px / 1000, 1e-3 * so.px / 1000);
  for (const char* k : {"px", "py", "k", "skew", "s1", "s2"}) EXPECT_TRUE(j["std"].contains(k)) << k;
  EXPECT_FALSE(j["views"][3]["used"].get<bool>());
  EXPECT_EQ(j["views"][3]["reason"], "pattern not found");
  EXPECT_EQ(j["views"][0]["pose"].size(), 6u);
  EXPECT_EQ(j["model_comparison"]["chosen"], "parallel");
}

// A key that is a list gave yaml-cpp's conversion error (no file named, exit 1 in the tools), not one line.
TEST(CalibrationYaml, AKeyThatIsAListIsRefusedNamingTheFile) {
  const std::string dir = test::scratchDirectory("calibration_yaml_list_key");
  std::ofstream(dir + "/calib.yaml") << "model: parallel\n[1, 2]: 3\n";
  try {
    loadCalibrationYaml(dir + "/calib.yaml");
    FAIL() << "a list key was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("calib.yaml: a key is not a plain name"), std::string::npos)
        << e.what();
  }
}

// A second YAML document ("---") would be dropped by a plain load: refused, naming the file.
TEST(CalibrationYaml, ASecondYamlDocumentIsRefusedNamingTheFile) {
  const std::string dir = test::scratchDirectory("calibration_yaml_two_documents");
  std::ofstream(dir + "/calib.yaml") << "model: parallel\n---\npx: 3\n";
  try {
    loadCalibrationYaml(dir + "/calib.yaml");
    FAIL() << "two documents were accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("calib.yaml: holds more than one YAML document"), std::string::npos)
        << e.what();
  }
}

// Found by the fuzz pass: a visp_xml name with bytes 0xff and 0x0e loaded, but did not come back the same
// from a save and a load. Refused on load, naming the key, and refused by the writer.
TEST(CalibrationYaml, AViSPFileNameThatIsNotPrintableUtf8IsRefusedOnLoadAndSave) {
  const std::string dir = test::scratchDirectory("calibration_yaml_visp_name");
  CalibrationFile f = CalibrationFile::from(perspectiveResult(DistortionModel::kNone), 50);
  f.visp_xml = "calib.xml";
  saveCalibrationYaml(f, dir + "/calib.yaml");
  std::stringstream good;
  good << std::ifstream(dir + "/calib.yaml").rdbuf();
  for (const std::string& bad : {std::string("\xff\xff") + "calib.xml", std::string("calib\x0e.xml")}) {
    std::string text = good.str();
    text.replace(text.find("visp_xml: calib.xml"), 19, "visp_xml: " + bad);
    std::ofstream(dir + "/bad.yaml", std::ios::binary | std::ios::trunc) << text;
    try {
      loadCalibrationYaml(dir + "/bad.yaml");
      ADD_FAILURE() << "accepted a visp_xml name of " << bad.size() << " bytes";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("bad.yaml: key visp_xml must be a file name of printable UTF-8"),
                std::string::npos)
          << e.what();
    }
    f.visp_xml = bad;
    EXPECT_THROW(saveCalibrationYaml(f, dir + "/out.yaml"), Error);
  }
  EXPECT_FALSE(std::ifstream(dir + "/out.yaml").good());
}

}  // namespace
}  // namespace semvs
