// The scene file's bounds: every numeric key within its documented range, NaN, infinities and empty values
// refused, required keys required, and the render budget (image size, blur, drift, pixel scales) enforced;
// each refusal one line naming the file and the key.
#include "example_scene.hpp"
#include "semvs/core/status.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>

namespace semvs {
namespace {

const std::string kScene = test::kExampleScene;

class SceneBounds : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test::scratchDirectory("SceneBounds");
    std::ofstream(dir_ + "/tex.png") << "the loader only checks that the texture is a regular file";
  }
  // The scene with the line starting with `key:` under `section` replaced by `line` ("" removes it), or
  // `line` added after the section's header when no such key is there.
  std::string edited(const std::string& key, const std::string& line) const {
    std::string text = kScene;
    const size_t at = text.find("  " + key + ":");
    if (at != std::string::npos) {
      const size_t end = text.find('\n', at) + 1;
      text.replace(at, end - at, line.empty() ? "" : "  " + line + "\n");
    } else {
      text.replace(text.find("sem:\n") + 5, 0, "  " + line + "\n");
    }
    return text;
  }
  std::string errorOf(const std::string& text) const {
    const std::string path = dir_ + "/scene.yaml";
    std::ofstream(path) << text;
    try {
      loadScene(path);
    } catch (const Error& e) {
      return e.what();
    }
    return "";
  }
  void expectRefused(const std::string& key, const std::string& line, const std::string& must_contain) const {
    const std::string e = errorOf(edited(key, line));
    EXPECT_NE(e.find(dir_ + "/scene.yaml: key '"), std::string::npos) << line << ": " << e;
    EXPECT_NE(e.find(must_contain), std::string::npos) << line << ": " << e;
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
  std::string dir_;
};

TEST_F(SceneBounds, TheExampleLoads) {
  EXPECT_EQ(errorOf(kScene), "");
}

TEST_F(SceneBounds, NanInfinityAndEmptyValuesAreRefusedNamingTheKey) {
  for (const char* key :
       {"magnification", "working_distance", "aperture", "screen_pixel", "px_per_m_per_mag"}) {
    for (const char* value : {".nan", ".inf", "-.inf", ""}) {
      const std::string line = std::string(key) + ": " + value;
      expectRefused(key, line, std::string("'sem.") + key + "': expected a number in [");
    }
    expectRefused(key, std::string(key) + ":", "got an empty value");
  }
  for (const char* key : {"probe_size", "drift_speed", "noise_scale", "brightness_per_wd", "contrast_per_wd",
                          "perspective_distance"})
    for (const char* value : {".nan", ".inf", ""})
      expectRefused(key, std::string(key) + ": " + value, std::string("'sem.") + key + "'");
  expectRefused("texture_pixel_size", "texture_pixel_size: .nan", "'sample.texture_pixel_size'");
}

TEST_F(SceneBounds, MissingRequiredKeysAreRefusedNamingTheKey) {
  for (const char* key : {"image_size", "magnification", "px_per_m_per_mag", "working_distance", "aperture",
                          "screen_pixel", "scan_speed", "projection", "seed", "texture_pixel_size"}) {
    const std::string e = errorOf(edited(key, ""));
    EXPECT_NE(e.find("scene.yaml: key '"), std::string::npos) << key << ": " << e;
    EXPECT_NE(e.find(std::string(".") + key + "'"), std::string::npos) << key << ": " << e;
    EXPECT_NE(e.find("the key is missing"), std::string::npos) << key << ": " << e;
  }
  // px and py stand in for px_per_m_per_mag.
  std::string text = edited("px_per_m_per_mag", "px: 8.97e6");
  text.replace(text.find("  px: 8.97e6\n"), 0, "  py: 8.97e6\n");
  EXPECT_EQ(errorOf(text), "");
}

TEST_F(SceneBounds, EachKeyHasItsPhysicalRange) {
  struct Case {
    const char* key;
    const char* line;
    const char* must_contain;
  } cases[] = {
      {"magnification", "magnification: 5", "'sem.magnification': expected a number in [10, 500000]"},
      {"magnification", "magnification: 1e6", "'sem.magnification'"},
      {"working_distance", "working_distance: 0.2",
       "'sem.working_distance': expected a number in [0.001, 0.05] m"},
      {"aperture", "aperture: 0.1", "'sem.aperture': expected a number in [1e-06, 0.001] m"},
      {"aperture", "aperture: 3", "'sem.aperture'"},
      {"screen_pixel", "screen_pixel: 1", "'sem.screen_pixel'"},
      {"probe_size", "probe_size: 1e-3", "'sem.probe_size': expected a number in [0, 1e-05] m"},
      {"drift_speed", "drift_speed: 1000", "'sem.drift_speed': expected a number in [0, 0.001] m/s"},
      {"noise_scale", "noise_scale: 1e9", "'sem.noise_scale'"},
      {"contrast_per_wd", "contrast_per_wd: 1e6", "'sem.contrast_per_wd'"},
      {"perspective_distance", "perspective_distance: 0", "'sem.perspective_distance'"},
      {"px_per_m_per_mag", "px_per_m_per_mag: 1e308", "'sem.px_per_m_per_mag'"},
      {"seed", "seed: -1", "'sem.seed'"},
      {"scan_bands", "scan_bands: 0", "'sem.scan_bands'"},
      {"image_size", "image_size: [16384, 16384]", "'sem.image_size': expected [width, height] in pixels"},
      {"image_size", "image_size: [8192, 8192]", "width x height at most 16777216, got [8192, 8192]"},
      {"image_size", "image_size: [8, 768]", "'sem.image_size'"},
      {"image_size", "image_size: [.nan, 768]", "'sem.image_size'"},
  };
  for (const Case& c : cases) expectRefused(c.key, c.line, c.must_contain);
  expectRefused("initial_pose", "initial_pose: [0, 0, 1e308, 0, 0, 0]", "'stage.initial_pose'");
  expectRefused("desired_pose", "desired_pose: [0, 0, 0, .nan, 0, 0]", "'stage.desired_pose'");
}

TEST_F(SceneBounds, PixelScalesStayWhereTheRendererIsExact) {
  std::string text = edited("px_per_m_per_mag", "px: 1e308");
  text.replace(text.find("  px: 1e308\n"), 0, "  py: 1e308\n");
  const std::string e = errorOf(text);
  EXPECT_NE(e.find("key 'sem.p"), std::string::npos) << e;
  EXPECT_NE(e.find("expected a number in [1000, 1e+11] pixels per metre"), std::string::npos) << e;
  // The product px_per_m_per_mag x magnification is bounded too.
  std::string big = edited("px_per_m_per_mag", "px_per_m_per_mag: 1e6");
  big = big.replace(big.find("magnification: 1000"), 19, "magnification: 500000");
  EXPECT_NE(errorOf(big).find("key 'sem.px_per_m_per_mag': pixels per metre on the sample"),
            std::string::npos)
      << errorOf(big);
  std::string skewed = edited("px_per_m_per_mag", "px: 8.97e6");
  skewed.replace(skewed.find("  px: 8.97e6\n"), 0, "  py: 8.97e4\n");
  EXPECT_NE(errorOf(skewed).find("key 'sem.py': px / py must be within [0.1, 10]"), std::string::npos)
      << errorOf(skewed);
}

TEST_F(SceneBounds, BlurBeyondTheRenderBudgetIsRefusedNamingTheCause) {
  // 1 mm aperture at 20000x: the start pose's 30 um of defocus is a blur of sigma = 460 pixels.
  std::string text = edited("aperture", "aperture: 1.0e-3");
  text.replace(text.find("magnification: 1000"), 19, "magnification: 20000");
  std::string e = errorOf(text);
  EXPECT_NE(e.find("key 'sem.aperture': the beam blur would reach sigma = "), std::string::npos) << e;
  EXPECT_NE(e.find("more than the renderer's budget of 256 pixels"), std::string::npos) << e;
  // A probe wider than the budget at focus names probe_size.
  std::string probe = edited("probe_size", "probe_size: 9e-6");
  probe.replace(probe.find("magnification: 1000"), 19, "magnification: 20000");
  e = errorOf(probe);
  EXPECT_NE(e.find("key 'sem.probe_size': the beam blur"), std::string::npos) << e;
  // The beam half-angle of a wide aperture at a short working distance.
  std::string wide = edited("aperture", "aperture: 1.0e-3");
  wide.replace(wide.find("working_distance: 5.0e-3"), 24, "working_distance: 2.0e-3");
  e = errorOf(wide);
  EXPECT_NE(e.find("key 'sem.aperture': the beam half-angle"), std::string::npos) << e;
}

TEST_F(SceneBounds, DriftFasterThanAPixelPerSecondIsRefused) {
  // 1000x: 1 pixel is 111 nm; 1e-6 m/s is 9 pixels per second.
  const std::string e = errorOf(edited("drift_speed", "drift_speed: 1e-6"));
  EXPECT_NE(e.find("key 'sem.drift_speed': expected at most 1 pixel per second"), std::string::npos) << e;
  EXPECT_EQ(errorOf(edited("drift_speed", "drift_speed: 1e-8")), "");
}

TEST_F(SceneBounds, ScanBandsAtMostTheImageHeight) {
  std::string text = edited("scan_bands", "scan_bands: 100");
  text.replace(text.find("[1024, 768]"), 11, "[64, 48]");
  EXPECT_NE(errorOf(text).find("key 'sem.scan_bands': expected at most the image height (48)"),
            std::string::npos)
      << errorOf(text);
}

TEST_F(SceneBounds, YamlErrorsNameTheFileAndNoYamlCppWording) {
  for (const char* text : {"sem: [1, 2\n", "? [a, b]\n: 1\n", "sem:\n  ? [a]\n  : 1\n"}) {
    const std::string e = errorOf(text);
    EXPECT_NE(e.find(dir_ + "/scene.yaml: "), std::string::npos) << e;
    EXPECT_EQ(e.find("yaml-cpp"), std::string::npos) << e;
    EXPECT_EQ(e.find("bad conversion"), std::string::npos) << e;
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
}

}  // namespace
}  // namespace semvs
