// yaml-cpp's parse errors as the loaders report them: one line naming the file. yaml-cpp puts the offending
// character in its message as it is, so a file with a NUL byte (found by fuzzing the device config) gave a
// message ending in a newline; every loader of a YAML file words the error through yamlErrorText.

#include "semvs/io/yaml_document.hpp"
#include "semvs/calibration/calibration_io.hpp"
#include "semvs/calibration/stage_calibration_file.hpp"
#include "semvs/devices/plugin.hpp"
#include "semvs/io/pattern_spec.hpp"
#include "semvs/io/scene.hpp"

#include "test_support.hpp"

#include <gtest/gtest.h>

#include <functional>
#include <string>
#include <vector>

namespace semvs {
namespace {

TEST(YamlDocument, ErrorTextOfARawControlCharacterIsOneLineWithThePlace) {
  try {
    (void)loadSingleYamlDocument(std::string("a: b\0\n", 6), "test");
    FAIL() << "a NUL byte in a plain scalar parsed";
  } catch (const YAML::Exception& e) {
    ASSERT_NE(e.msg.find('\n'), std::string::npos) << "yaml-cpp no longer puts the character in: " << e.msg;
    const std::string text = yamlErrorText(e);
    EXPECT_EQ(text.find_first_of("\n\r"), std::string::npos) << text;
    EXPECT_EQ(text.rfind("line 2, column 1: ", 0), 0u) << text;
  }
}

TEST(YamlDocument, EveryYamlLoaderRefusesANulByteWithOneLineNamingTheFile) {
  const std::string dir = test::scratchDirectory("yaml_nul");
  const std::string path = dir + "/file.yaml";
  test::writeFile(path, std::string("a: b\0\n", 6));
  const std::vector<std::pair<std::string, std::function<void()>>> loaders = {
      {"scene", [&] { (void)loadScene(path); }},
      {"pattern", [&] { (void)loadPatternSpec(path); }},
      {"calibration", [&] { (void)loadCalibrationYaml(path); }},
      {"device config", [&] { (void)readDeviceConfig(path); }},
  };
  for (const auto& [name, load] : loaders) {
    const std::string message = test::errorOf(load);
    EXPECT_NE(message.find(path), std::string::npos) << name << ": " << message;
    EXPECT_EQ(message.find_first_of("\n\r"), std::string::npos) << name << ": " << message;
    EXPECT_NE(message.find("not valid YAML"), std::string::npos) << name << ": " << message;
  }
}

// A key is echoed in "unknown key" refusals: a carriage return inside it (found by fuzzing calib.yaml) must
// not split the message.
TEST(YamlDocument, UnknownKeyWithAControlCharacterIsRefusedOnOneLine) {
  const std::string dir = test::scratchDirectory("yaml_key");
  const std::string path = dir + "/file.yaml";
  test::writeFile(path, "m\rodel: parallel\n");
  const std::vector<std::pair<std::string, std::function<void()>>> loaders = {
      {"scene", [&] { (void)loadScene(path); }},
      {"pattern", [&] { (void)loadPatternSpec(path); }},
      {"calibration", [&] { (void)loadCalibrationYaml(path); }},
      {"stage calibration", [&] { (void)loadStageCalibration(path); }},
      {"beam model", [&] { (void)loadBeamModel(path); }},
  };
  for (const auto& [name, load] : loaders) {
    const std::string message = test::errorOf(load);
    EXPECT_NE(message.find(path), std::string::npos) << name << ": " << message;
    EXPECT_EQ(message.find_first_of("\n\r"), std::string::npos) << name << ": " << message;
  }
}

}  // namespace
}  // namespace semvs
