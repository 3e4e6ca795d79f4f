// Reading user-named files: only regular files within a size limit, a FIFO refused without blocking, image
// headers checked before decoding; every refusal one line naming the file.
#include "semvs/io/input_file.hpp"
#include "semvs/core/status.hpp"
#include "test_support.hpp"

#include <opencv2/imgcodecs.hpp>

#include <gtest/gtest.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <cstdio>
#include <fstream>
#include <functional>

namespace semvs {
namespace {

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
      const std::string e = test::errorOf([&] {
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
  EXPECT_NE(test::errorOf([&] {
              readInputImage(dir + "/ok.png", cv::IMREAD_UNCHANGED, "image", 1000);
            }).find("ok.png: the image header says 48 x 32 pixels, expected at least 1 x 1 and at most 1000"),
            std::string::npos);
  std::ofstream(dir + "/cut.png", std::ios::binary) << bytes.substr(0, bytes.size() - 8);
  EXPECT_NE(test::errorOf([&] {
              readInputImage(dir + "/cut.png", cv::IMREAD_UNCHANGED, "image");
            }).find("cut.png: truncated PNG"),
            std::string::npos);
  std::ofstream(dir + "/huge.pgm", std::ios::binary) << "P5\n# comment\n100000 100000\n255\n";
  EXPECT_NE(test::errorOf([&] {
              readInputImage(dir + "/huge.pgm", cv::IMREAD_UNCHANGED, "image");
            }).find("huge.pgm: the image header says 100000 x 100000 pixels"),
            std::string::npos);
  std::ofstream(dir + "/text.png") << "not an image";
  EXPECT_NE(test::errorOf([&] {
              readInputImage(dir + "/text.png", cv::IMREAD_UNCHANGED, "image");
            }).find("text.png: not an image OpenCV can decode"),
            std::string::npos);
}

std::string encoded(const std::string& ext, const cv::Mat& image) {
  std::vector<uchar> bytes;
  EXPECT_TRUE(cv::imencode(ext, image, bytes));
  return std::string(bytes.begin(), bytes.end());
}

// JPEG and TIFF were decoded before their size was known: a crafted header made OpenCV allocate for it.
TEST(InputFile, JpegAndTiffSizesAreReadFromTheirHeadersBeforeDecoding) {
  const std::string dir = test::scratchDirectory("InputFileJpegTiff");
  const cv::Mat image(32, 48, CV_8UC1, cv::Scalar(90));
  for (const std::string ext : {".jpg", ".tif"}) {
    const std::string bytes = encoded(ext, image);
    std::uint64_t w = 0, h = 0;
    ASSERT_TRUE(imageHeaderSize(bytes, &w, &h)) << ext;
    EXPECT_EQ(w, 48u) << ext;
    EXPECT_EQ(h, 32u) << ext;
    const std::string path = dir + "/small" + ext;
    test::writeFile(path, bytes);
    EXPECT_EQ(readInputImage(path, cv::IMREAD_UNCHANGED, "image").cols, 48);
    const std::string e = test::errorOf([&] { readInputImage(path, cv::IMREAD_UNCHANGED, "image", 1000); });
    EXPECT_NE(e.find("small" + ext + ": the image header says 48 x 32 pixels"), std::string::npos) << e;
  }
  // A progressive JPEG's SOF2 saying 30000 x 30000, and a big-endian TIFF (ImageWidth a LONG, ImageLength a
  // SHORT): refused from the header, never handed to the decoder.
  const std::string jpeg =
      std::string("\xff\xd8\xff\xe0\x00\x10JFIF\0\x01\x01\0\0\x01\0\x01\0\0", 20) +
      std::string("\xff\xc2\x00\x11\x08\x75\x30\x75\x30\x03\x01\x22\x00\x02\x11\x01\x03\x11\x01", 19);
  const std::string tiff = std::string("MM\0*\0\0\0\x08\0\x02", 10) +
                           std::string("\x01\x00\x00\x04\x00\x00\x00\x01\x00\x01\x86\xa0", 12) +
                           std::string("\x01\x01\x00\x03\x00\x00\x00\x01\x4e\x20\x00\x00", 12) +
                           std::string(4, '\0');
  const std::pair<std::string, std::string> crafted[] = {{"huge.jpg", jpeg}, {"huge.tif", tiff}};
  const std::string says[] = {"30000 x 30000", "100000 x 20000"};
  for (int k = 0; k < 2; ++k) {
    const std::string path = dir + "/" + crafted[k].first;
    test::writeFile(path, crafted[k].second);
    const std::string e = test::errorOf([&] { readInputImage(path, cv::IMREAD_UNCHANGED, "image"); });
    EXPECT_NE(e.find(crafted[k].first + ": the image header says " + says[k] + " pixels"), std::string::npos)
        << e;
  }
}

// A JPEG cut short was decoded without a word, its missing rows grey; one cut and closed with an
// end-of-image marker made libjpeg print "Corrupt JPEG data: ..." on the tool's stderr, and was used too.
TEST(InputFile, TruncatedAndCorruptJpegsAreRefusedInOneLineAndNothingReachesStderr) {
  const std::string dir = test::scratchDirectory("InputFileCutJpeg");
  cv::Mat noise(256, 256, CV_8UC1);
  cv::randu(noise, 0, 255);
  const std::string bytes = encoded(".jpg", noise);
  test::writeFile(dir + "/cut.jpg", bytes.substr(0, bytes.size() / 2));
  EXPECT_NE(test::errorOf([&] {
              readInputImage(dir + "/cut.jpg", cv::IMREAD_UNCHANGED, "image");
            }).find("cut.jpg: truncated JPEG (no end-of-image marker after the scan)"),
            std::string::npos);
  const std::string path = dir + "/corrupt.jpg";
  test::writeFile(path, bytes.substr(0, bytes.size() / 2) + "\xff\xd9");
  // This test's own stderr goes to a file for the call, to see whether anything was printed there.
  const std::string err_file = dir + "/stderr.txt";
  std::fflush(stderr);
  const int saved = ::dup(2);
  const int fd = ::open(err_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
  ASSERT_GE(fd, 0);
  ::dup2(fd, 2);
  ::close(fd);
  const std::string e = test::errorOf([&] { readInputImage(path, cv::IMREAD_UNCHANGED, "image"); });
  std::fflush(stderr);
  ::dup2(saved, 2);
  ::close(saved);
  EXPECT_EQ(test::readFile(err_file), "");
  EXPECT_NE(e.find("corrupt.jpg: corrupt image data (the decoder says: Corrupt JPEG data: premature end of "
                   "data segment)"),
            std::string::npos)
      << e;
  EXPECT_EQ(e.find('\n'), std::string::npos) << e;
}

}  // namespace
}  // namespace semvs
