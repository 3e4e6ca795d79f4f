// Reading user-named files: only regular files within a size limit, a FIFO refused without blocking, image
// headers checked before decoding; every refusal one line naming the file.
#include "semvs/io/input_file.hpp"
#include "semvs/core/status.hpp"
#include "test_support.hpp"

#include <opencv2/imgcodecs.hpp>

#include <gtest/gtest.h>

#include <sys/stat.h>
#include <fstream>
#include <functional>

namespace semvs {
namespace {

std::string errorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(InputFile, ReadsARegularFile) {
  const std::string dir = test::scratchDirectory("InputFileRegular");
  std::ofstream(dir + "/a.yaml") << "type: chessboard\n";
  EXPECT_EQ(readInputFile(dir + "/a.yaml", 100, "pattern"), "type: chessboard\n");
}

TEST(InputFile, RefusesSpecialFilesAndOversizedFilesInOneLine) {
  const std::string dir = test::scratchDirectory("InputFileSpecial");
  const std::string fifo = dir + "/fifo.yaml";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  std::ofstream(dir + "/big.yaml") << std::string(2000, 'x');
  struct Case {
    std::string path, must_contain;
  } cases[] = {
      {fifo, fifo + ": is a FIFO (named pipe), expected a regular scene file"},
      {dir, dir + ": is a directory, expected a scene file"},
      {"/dev/zero", "/dev/zero: is a device, expected a regular scene file"},
      {dir + "/none.yaml", dir + "/none.yaml: scene file not found"},
      {dir + "/big.yaml", dir + "/big.yaml: is 2000 bytes, more than the 0 MiB allowed for a scene file"},
      {"", "expected the path of a scene file, got an empty string"},
  };
  for (const Case& c : cases) {
    for (const bool read : {true, false}) {
      const std::string e = errorOf([&] {
        if (read)
          readInputFile(c.path, 1000, "scene");
        else
          checkInputFile(c.path, 1000, "scene");
      });
      EXPECT_NE(e.find(c.must_contain), std::string::npos) << e;
      EXPECT_EQ(e.find('\n'), std::string::npos) << e;
    }
  }
}

TEST(InputFile, ImageHeadersAreCheckedBeforeDecoding) {
  const std::string dir = test::scratchDirectory("InputFileImage");
  std::vector<uchar> png;
  ASSERT_TRUE(cv::imencode(".png", cv::Mat(32, 48, CV_8UC1, cv::Scalar(7)), png));
  const std::string bytes(png.begin(), png.end());
  std::uint64_t w = 0, h = 0;
  ASSERT_TRUE(imageHeaderSize(bytes, &w, &h));
  EXPECT_EQ(w, 48u);
  EXPECT_EQ(h, 32u);
  std::ofstream(dir + "/ok.png", std::ios::binary) << bytes;
  const cv::Mat ok = readInputImage(dir + "/ok.png", cv::IMREAD_UNCHANGED, "image");
  EXPECT_EQ(ok.cols, 48);
  EXPECT_EQ(ok.rows, 32);
  // The same image is too large under a limit of 1000 pixels: refused from its header.
  EXPECT_NE(errorOf([&] {
              readInputImage(dir + "/ok.png", cv::IMREAD_UNCHANGED, "image", 1000);
            }).find("ok.png: the image header says 48 x 32 pixels, expected at least 1 x 1 and at most 1000"),
            std::string::npos);
  std::ofstream(dir + "/cut.png", std::ios::binary) << bytes.substr(0, bytes.size() - 8);
  EXPECT_NE(errorOf([&] {
              readInputImage(dir + "/cut.png", cv::IMREAD_UNCHANGED, "image");
            }).find("cut.png: truncated PNG"),
            std::string::npos);
  std::ofstream(dir + "/huge.pgm", std::ios::binary) << "P5\n# comment\n100000 100000\n255\n";
  EXPECT_NE(errorOf([&] {
              readInputImage(dir + "/huge.pgm", cv::IMREAD_UNCHANGED, "image");
            }).find("huge.pgm: the image header says 100000 x 100000 pixels"),
            std::string::npos);
  std::ofstream(dir + "/text.png") << "not an image";
  EXPECT_NE(errorOf([&] {
              readInputImage(dir + "/text.png", cv::IMREAD_UNCHANGED, "image");
            }).find("text.png: not an image OpenCV can decode"),
            std::string::npos);
}

}  // namespace
}  // namespace semvs
