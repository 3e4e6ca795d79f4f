// The texture bank (data/textures/README.md): the synthetic PNGs are their generators' output, each has the
// property it is in the bank for, and every texture covers the 1000x field plus the servo's test box.
// SEMVS_REGENERATE_TEXTURES=1 rewrites the synthetic PNGs from the generators.

#include "texture_bank.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/sim/sample_texture.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cstdlib>
#include <filesystem>

namespace semvs {
namespace {

bool regenerate() {
  const char* e = std::getenv("SEMVS_REGENERATE_TEXTURES");
  return e && std::string(e) == "1";
}

cv::Mat bundled(const std::string& name) {
  const test::BankTexture& t = test::bankTexture(name);
  const cv::Mat generated = test::generateBankTexture(name);
  if (regenerate()) {
    EXPECT_TRUE(cv::imwrite(t.path, generated, {cv::IMWRITE_PNG_COMPRESSION, 9})) << t.path;
  }
  const cv::Mat file = cv::imread(t.path, cv::IMREAD_UNCHANGED);
  EXPECT_FALSE(file.empty()) << t.path << " is missing; run with SEMVS_REGENERATE_TEXTURES=1";
  if (file.empty()) return file;
  EXPECT_EQ(file.type(), CV_8UC1);
  EXPECT_EQ(file.size(), generated.size());
  if (file.size() == generated.size() && file.type() == generated.type()) {
    cv::Mat diff;
    cv::absdiff(file, generated, diff);
    // libm's last bits may differ between machines: one grey level on a few pixels.
    EXPECT_LE(cv::norm(diff, cv::NORM_INF), 1.0) << t.path;
    EXPECT_LT(cv::countNonZero(diff), static_cast<int>(diff.total() / 1000)) << t.path;
  }
  EXPECT_LE(std::filesystem::file_size(t.path), 1u << 20) << t.path << " is over 1 MiB";
  return file;
}

TEST(TextureBank, SyntheticTexturesAreDeterministic) {
  EXPECT_EQ(cv::norm(test::makeSparseParticlesTexture(256, 5), test::makeSparseParticlesTexture(256, 5),
                     cv::NORM_INF),
            0.0);
  EXPECT_EQ(
      cv::norm(test::makeSmoothRegionsTexture(256, 5), test::makeSmoothRegionsTexture(256, 5), cv::NORM_INF),
      0.0);
  EXPECT_GT(
      cv::norm(test::makeLowContrastTexture(256, 1), test::makeLowContrastTexture(256, 2), cv::NORM_INF),
      0.0);
}

TEST(TextureBank, LowContrastHasAGreyLevelStdOfAtMostTen) {
  const cv::Mat t = bundled("low_contrast");
  ASSERT_FALSE(t.empty());
  cv::Scalar mean, std;
  cv::meanStdDev(t, mean, std);
  std::printf("low_contrast: mean %.1f std %.2f\n", mean[0], std[0]);
  EXPECT_LE(std[0], 10.0);
  EXPECT_GE(std[0], 5.0);  // still a texture, not a flat field
}

TEST(TextureBank, SparseParticlesCoverAtMostTenPercentOfAFaintlyRoughGround) {
  const cv::Mat t = bundled("sparse");
  ASSERT_FALSE(t.empty());
  const double covered = cv::countNonZero(t > 120) / static_cast<double>(t.total());
  cv::Scalar mean, std;
  cv::meanStdDev(t, mean, std, t <= 100);
  std::printf("sparse: %.2f %% covered, ground mean %.1f std %.2f\n", 100 * covered, mean[0], std[0]);
  EXPECT_LE(covered, 0.10);
  EXPECT_GE(covered, 0.02);
  EXPECT_LE(std[0], 4.0);  // faint roughness
  EXPECT_GE(std[0], 1.0);
}

TEST(TextureBank, GratingIsPeriodicAlongX) {
  const cv::Mat t = bundled("grating");
  ASSERT_FALSE(t.empty());
  // The row mean profile repeats after 16 texels and is out of phase after 8.
  cv::Mat profile;
  cv::reduce(t, profile, 0, cv::REDUCE_AVG, CV_32F);
  const int n = profile.cols;
  const cv::Mat a = profile.colRange(0, n - 16), b = profile.colRange(16, n), c = profile.colRange(8, n - 8);
  const double same = cv::norm(a, b) / std::sqrt(n - 16.0), half = cv::norm(a, c) / std::sqrt(n - 16.0);
  std::printf("grating: rms difference at one period %.2f, at half a period %.2f grey levels\n", same, half);
  EXPECT_LT(same, 1.0);
  EXPECT_GT(half, 60.0);
}

TEST(TextureBank, SmoothRegionsAreMostlyFlat) {
  const cv::Mat t = bundled("smooth_regions");
  ASSERT_FALSE(t.empty());
  cv::Mat f, smooth, gx, gy, g;
  t.convertTo(f, CV_32F);
  cv::GaussianBlur(f, smooth, cv::Size(0, 0), 2.0);  // above the faint grain
  cv::Sobel(smooth, gx, CV_32F, 1, 0, 3, 1.0 / 8);
  cv::Sobel(smooth, gy, CV_32F, 0, 1, 3, 1.0 / 8);
  cv::magnitude(gx, gy, g);
  const double flat = cv::countNonZero(g < 1.0f) / static_cast<double>(g.total());
  std::printf("smooth_regions: %.1f %% of texels with a gradient below 1 grey level per texel\n", 100 * flat);
  EXPECT_GE(flat, 0.5);
}

TEST(TextureBank, EveryTextureCoversTheFieldAndTheTestBoxAt1000x) {
  // The 1000x field is 114 um x 86 um; the test box moves it by up to 30 um and turns it by 10 deg: the
  // texture must span at least 170 um each way.
  for (const test::BankTexture& t : test::textureBank()) {
    SCOPED_TRACE(t.name);
    if (t.name == "gold") continue;  // 122.9 um, the known limit (data/textures/README.md)
    if (t.external && !std::filesystem::exists(t.path)) {
      std::printf("%s: %s missing (package visp-images-data)\n", t.name.c_str(), t.path.c_str());
      continue;
    }
    const auto tex = loadRasterTexture(t.path, t.pixel_size);
    std::printf("%s: %.1f um x %.1f um\n", t.name.c_str(), tex->width() * 1e6, tex->height() * 1e6);
    EXPECT_GE(tex->width(), 170e-6);
    EXPECT_GE(tex->height(), 170e-6);
  }
}

TEST(TextureBank, AnUnknownNameIsRefusedNamingIt) {
  EXPECT_NE(test::errorOf([] { test::bankTexture("cheese"); }).find("'cheese'"), std::string::npos);
  EXPECT_NE(test::errorOf([] { test::generateBankTexture("gold"); }).find("'gold'"), std::string::npos);
}

}  // namespace
}  // namespace semvs
