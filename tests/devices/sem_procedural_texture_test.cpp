// The bundled textures are the procedural generators' output (their provenance), and the generators are
// deterministic and have the properties data/textures/README.md claims.
// SEMVS_REGENERATE_TEXTURES=1 rewrites data/textures/gold.png and rig.png from the generators.

#include "devices/sim/render_procedural_textures.hpp"

#include "semvs/core/status.hpp"

#include "test_support.hpp"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cstdlib>
#include <filesystem>

namespace semvs {
namespace {

// The parameters the bundled files were made with (README.md says the same).
constexpr int kGoldSize = 2048;
constexpr uint64_t kGoldSeed = 20261214;
constexpr int kRigSize = 2048;
constexpr double kRigSquare = 4e-6 / 60e-9;  // 4 um squares at 60 nm per texel
constexpr double kRigPitch = 8e-6 / 60e-9;   // 8 um pitch
constexpr uint64_t kRigSeed = 7;

bool regenerate() {
  const char* e = std::getenv("SEMVS_REGENERATE_TEXTURES");
  return e && std::string(e) == "1";
}

void expectSameImage(const cv::Mat& generated, const std::string& path) {
  if (regenerate()) {
    ASSERT_TRUE(cv::imwrite(path, generated, {cv::IMWRITE_PNG_COMPRESSION, 9})) << path;
  }
  const cv::Mat bundled = cv::imread(path, cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(bundled.empty()) << path << " is missing; run with SEMVS_REGENERATE_TEXTURES=1";
  ASSERT_EQ(bundled.type(), CV_8UC1);
  ASSERT_EQ(bundled.size(), generated.size());
  cv::Mat diff;
  cv::absdiff(bundled, generated, diff);
  double max_diff;
  cv::minMaxLoc(diff, nullptr, &max_diff);
  // libm's last bits may differ between machines: allow one grey level on a few pixels.
  EXPECT_LE(max_diff, 1.0) << path;
  EXPECT_LT(cv::countNonZero(diff), static_cast<int>(diff.total() / 1000)) << path;
}

TEST(ProceduralTexture, GoldIsDeterministicAndLooksLikeGoldOnCarbon) {
  const cv::Mat a = makeGoldOnCarbonTexture(512, 3), b = makeGoldOnCarbonTexture(512, 3);
  const cv::Mat c = makeGoldOnCarbonTexture(512, 4);
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(a, c, cv::NORM_L1) / a.total(), 5.0);

  // Two populations of grey: carbon (dark) and gold (bright), gold covering roughly a quarter.
  cv::Mat gold_mask = a > 140;
  const double coverage = cv::countNonZero(gold_mask) / static_cast<double>(a.total());
  EXPECT_GT(coverage, 0.15);
  EXPECT_LT(coverage, 0.35);
  const double carbon_mean = cv::mean(a, ~gold_mask)[0], gold_mean = cv::mean(a, gold_mask)[0];
  EXPECT_LT(carbon_mean, 90);
  EXPECT_GT(gold_mean, 160);
  // The carbon is finely textured, not flat.
  cv::Scalar m, s;
  cv::meanStdDev(a, m, s, ~gold_mask);
  EXPECT_GT(s[0], 5.0);
  // Particles of various sizes: connected components with areas spanning more than 30x.
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(gold_mask, labels, stats, centroids);
  int small = 0, large = 0;
  for (int i = 1; i < n; ++i) {
    const int area = stats.at<int>(i, cv::CC_STAT_AREA);
    small += area < 30;
    large += area > 1000;
  }
  EXPECT_GT(small, 50);
  EXPECT_GT(large, 2);
  // Bright rims: inside a large particle the grey rises towards the edge.
  for (int i = 1; i < n; ++i) {
    if (stats.at<int>(i, cv::CC_STAT_AREA) < 1000) continue;
    cv::Mat one = labels == i, inner;
    cv::erode(one, inner, cv::Mat(), cv::Point(-1, -1), 4);
    const cv::Mat rim = one & ~inner;
    EXPECT_GT(cv::mean(a, rim)[0], cv::mean(a, inner)[0] + 5) << "particle " << i;
    break;
  }
}

TEST(ProceduralTexture, RigHasTheGridOfSquaresAndTheOrientationMark) {
  const cv::Mat rig = makeSquareRigTexture(512, 20, 40, 1);
  const cv::Mat mask = rig > 128;
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids) - 1;
  // floor((256 - 20) / 40) = 5 squares each side of the centre: 11 x 11 minus the mark.
  EXPECT_EQ(n, 11 * 11 - 1);
  // The mark: no square centred one pitch right and below the centre.
  EXPECT_LT(rig.at<uchar>(256 + 40, 256 + 40), 128);
  EXPECT_GT(rig.at<uchar>(256, 256), 128);
  EXPECT_THROW(makeSquareRigTexture(512, 40, 20, 1), Error);
}

TEST(ProceduralTexture, BundledFilesAreTheGeneratorsOutput) {
  const std::string dir = test::dataPath("textures");
  expectSameImage(makeGoldOnCarbonTexture(kGoldSize, kGoldSeed), dir + "/gold.png");
  expectSameImage(makeSquareRigTexture(kRigSize, kRigSquare, kRigPitch, kRigSeed), dir + "/rig.png");
  for (const char* f : {"/gold.png", "/rig.png"})
    EXPECT_LT(std::filesystem::file_size(dir + f), 6u << 20) << f;
}

}  // namespace
}  // namespace semvs
