// The scene file contract: the documented keys load as written, and every bad file gives one line that
// names the file, the key and what was expected.
#include "semvs/io/scene.hpp"
#include "example_scene.hpp"
#include "semvs/core/status.hpp"
#include "semvs/io/atomic_file.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

namespace semvs {
namespace {

namespace fs = std::filesystem;

class SceneFile : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test::scratchDirectory(::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::ofstream(dir_ + "/tex.png") << "not really a png, but the loader only checks that it exists";
  }
  std::string write(const std::string& text) {
    const std::string path = dir_ + "/scene.yaml";
    std::ofstream(path) << text;
    return path;
  }
  std::string errorOf(const std::string& text) {
    try {
      loadScene(write(text));
    } catch (const Error& e) {
      return e.what();
    }
    return "";
  }
  std::string dir_;
};

// The example of docs/scene-file.md ("Issue" in these names: the specification the scene file was written to;
// kept so that the ctest names stay the same).
const char* const kIssueExample = test::kExampleScene;

TEST_F(SceneFile, LoadsTheIssueExample) {
  const Scene s = loadScene(write(kIssueExample));
  EXPECT_EQ(s.sem.width, 1024u);
  EXPECT_EQ(s.sem.height, 768u);
  EXPECT_DOUBLE_EQ(s.sem.pxPerMetre(), 8970.0 * 1000);
  EXPECT_DOUBLE_EQ(s.sem.working_distance, 5e-3);
  EXPECT_EQ(s.sem.scan_speed, 2);
  EXPECT_EQ(s.sem.projection, CameraModelKind::kParallel);
  EXPECT_EQ(s.sample.texture, fs::path(dir_ + "/tex.png").lexically_normal().string());
  EXPECT_DOUBLE_EQ(s.sample.texture_pixel_size, 20e-9);
  EXPECT_DOUBLE_EQ(s.stage.initial_pose.x, 1e-6);
  EXPECT_DOUBLE_EQ(s.stage.initial_pose.rz_deg, 3);
  EXPECT_DOUBLE_EQ(s.stage.desired_pose.rx_deg, 5);
  // DOF = 2 delta WD / (A M): 2 * 1e-4 * 5e-3 / (30e-6 * 1000) = 33.3 um.
  EXPECT_NEAR(s.sem.depthOfField(), 33.333e-6, 1e-9);
}

TEST_F(SceneFile, SaveThenLoadGivesTheSameScene) {
  Scene s = loadScene(write(kIssueExample));
  s.sem.magnification = 2500;
  s.sem.scan_speed = 5;
  saveScene(s, dir_ + "/copy.yaml");
  const Scene t = loadScene(dir_ + "/copy.yaml");
  EXPECT_DOUBLE_EQ(t.sem.magnification, 2500);
  EXPECT_EQ(t.sem.scan_speed, 5);
  EXPECT_EQ(t.sample.texture, s.sample.texture);
  EXPECT_DOUBLE_EQ(t.stage.initial_pose.z, s.stage.initial_pose.z);
}

TEST_F(SceneFile, BadFilesNameTheFileTheKeyAndTheExpectation) {
  auto replace = [](std::string text, const std::string& from, const std::string& to) {
    const size_t at = text.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    return text.replace(at, from.size(), to);
  };
  const std::string base = kIssueExample;
  struct Case {
    std::string text, must_contain;
  } cases[] = {
      {replace(base, "magnification: 1000", "magnification: -3"),
       "'sem.magnification': expected a number in [10, 500000], got '-3'"},
      {replace(base, "magnification: 1000", "magnification: 0"),
       "'sem.magnification': expected a number in [10, 500000], got '0'"},
      {replace(base, "magnification: 1000", "magnification: lots"),
       "'sem.magnification': expected a number in [10, 500000], got 'lots'"},
      {replace(base, "projection: parallel", "projection: fisheye"),
       "'sem.projection': expected parallel or perspective, got 'fisheye'"},
      {replace(base, "scan_speed: 2", "scan_speed: 9"), "'sem.scan_speed': expected an integer in [1, 8]"},
      {replace(base, "scan_speed: 2", "scan_speed: 2.5"), "'sem.scan_speed'"},
      {replace(base, "image_size: [1024, 768]", "image_size: [1024]"), "'sem.image_size'"},
      {replace(base, "texture: tex.png", "texture: missing.png"), "'sample.texture': file"},
      {replace(base, "  texture: tex.png\n", ""),
       "'sample.texture': expected the path of a grayscale image, got nothing"},
      {replace(base, "initial_pose: [1.0e-6, 0, 30.0e-6, 0.5, 0, 3]", "initial_pose: [1, 2]"),
       "'stage.initial_pose': expected 6 numbers"},
      {replace(base, "working_distance: 5.0e-3", "working_distance: .nan"), "'sem.working_distance'"},
      {replace(base, "seed: 1", "sed: 1"), "unknown key 'sem.sed'"},
      {replace(base, "sample:", "sampel:"), "unknown section 'sampel'"},
      {"sem: [1, 2\n", "not valid YAML"},
  };
  for (const Case& c : cases) {
    const std::string err = errorOf(c.text);
    EXPECT_NE(err.find(c.must_contain), std::string::npos) << "error was: " << err;
    EXPECT_NE(err.find("scene.yaml"), std::string::npos) << err;
    EXPECT_EQ(err.find('\n'), std::string::npos) << err;
  }
  try {
    loadScene(dir_ + "/nope.yaml");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("nope.yaml: scene file not found"), std::string::npos);
  }
}

TEST(AtomicFile, FailedWriteLeavesThePreviousFileUntouched) {
  const std::string dir = test::scratchDirectory("AtomicFile");
  const std::string path = dir + "/out.txt";
  writeFileAtomically(path, "first");
  // A directory where the temporary file should go makes the write fail before the rename.
  EXPECT_THROW(writeFileAtomically(dir + "/no_such_dir/out.txt", "x"), Error);
  // Renaming onto a directory fails: the directory stays and no temporary file is left behind.
  fs::create_directories(dir + "/a_dir");
  EXPECT_THROW(writeFileAtomically(dir + "/a_dir", "x"), Error);
  std::ifstream in(path);
  std::string content((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(content, "first");
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir)) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

// A key that is a list or a map (a case the scene fuzz target reaches) is a bad file like any other: one line
// naming the file, not a yaml-cpp conversion error.
TEST_F(SceneFile, AKeyThatIsAListOrAMapIsRefusedNamingTheFile) {
  const std::string texts[] = {std::string("[a, b]: 1\n") + kIssueExample,
                               std::string(kIssueExample) + "  ? {x: 1}\n  : 2\n"};
  for (const std::string& text : texts) {
    const std::string err = errorOf(text);
    EXPECT_NE(err.find("scene.yaml: "), std::string::npos) << "error was: " << err;
    EXPECT_NE(err.find("not a plain name"), std::string::npos) << "error was: " << err;
  }
}

// yaml-cpp would drop a second document and keep the first of two equal keys: both are refused.
TEST_F(SceneFile, ASecondDocumentOrAKeyGivenTwiceIsRefusedNamingTheFile) {
  const std::string base = kIssueExample;
  const std::string two_documents =
      base.substr(0, base.find("stage:")) + "---\n" + base.substr(base.find("stage:"));
  std::string twice = base;
  twice.insert(twice.find("  seed: 1"), "  magnification: 5000\n");
  const std::string sem_twice = base + "sem:\n  foo: 1\n";
  const std::pair<std::string, std::string> cases[] = {{two_documents, "holds more than one YAML document"},
                                                       {twice, "key 'magnification' is given twice"},
                                                       {sem_twice, "key 'sem' is given twice"}};
  for (const auto& [text, must_contain] : cases) {
    const std::string err = errorOf(text);
    EXPECT_NE(err.find("scene.yaml: "), std::string::npos) << "error was: " << err;
    EXPECT_NE(err.find(must_contain), std::string::npos) << "error was: " << err;
  }
}

// The error echoed a 10 MB value whole, newlines and all.
TEST_F(SceneFile, LongValueIsEchoedCutAndOnOneLine) {
  std::string text = kIssueExample;
  const std::string from = "projection: parallel";
  text.replace(text.find(from), from.size(),
               "projection: \"para\\nllel\\r" + std::string(10 << 20, 'p') + "\"");
  const std::string e = errorOf(text);
  EXPECT_NE(e.find("key 'sem.projection': expected parallel or perspective, got 'para llel " +
                   std::string(50, 'p') + "...'"),
            std::string::npos)
      << e.substr(0, 300);
  EXPECT_LT(e.size(), 400u);
  EXPECT_EQ(e.find_first_of("\n\r"), std::string::npos);
  // An unknown key of that size too.
  const std::string key_text = std::string(kIssueExample) + "  ? " + std::string(1 << 20, 'k') + "\n  : 1\n";
  const std::string k = errorOf(key_text);
  EXPECT_NE(k.find("unknown key 'stage." + std::string(60, 'k') + "...'"), std::string::npos)
      << k.substr(0, 300);
  EXPECT_LT(k.size(), 400u);
}

// A path is shown whole (a user needs all of it), yet a carriage return in it (a fuzzer's finding: the
// texture "tex\rces/gold.png" that does not exist) must not break the one-line message.
TEST_F(SceneFile, ATexturePathWithACarriageReturnIsNamedOnOneLine) {
  std::string text = kIssueExample;
  const std::string from = "texture: tex.png";
  ASSERT_NE(text.find(from), std::string::npos);
  text.replace(text.find(from), from.size(), "texture: \"tex\\rces/gold.png\"");
  const std::string e = errorOf(text);
  EXPECT_NE(e.find("key 'sample.texture': file " + dir_ + "/tex ces/gold.png: texture file not found"),
            std::string::npos)
      << e;
  EXPECT_EQ(e.find_first_of("\n\r"), std::string::npos) << e;
}

}  // namespace
}  // namespace semvs
