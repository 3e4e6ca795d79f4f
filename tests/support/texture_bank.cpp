#include "texture_bank.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/imgproc.hpp>

#include <cmath>

namespace semvs::test {

namespace {

const std::string kVispImages = "/usr/share/visp-images-data/ViSP-images/";
constexpr int kSyntheticSize = 1024;
constexpr double kSyntheticPixel = 240e-9;  // 1024 texels: 246 um, the 1000x field plus the test box

// splitmix64 (Steele, Lea and Flood, "Fast splittable pseudorandom number generators"): the same stream
// on every platform, unlike std:: distributions.
class Stream {
 public:
  explicit Stream(uint64_t seed) : state_(seed) {}
  double uniform() {  // [0, 1)
    uint64_t z = (state_ += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    z ^= z >> 31;
    return static_cast<double>(z >> 11) * 0x1.0p-53;
  }
  double normal() {  // Box-Muller, one of the pair
    const double u = 1.0 - uniform(), v = uniform();
    return std::sqrt(-2.0 * std::log(u)) * std::cos(2 * M_PI * v);
  }

 private:
  uint64_t state_;
};

// White Gaussian noise smoothed at sigma texels, scaled to unit std.
cv::Mat smoothNoise(int size, double sigma, Stream& rng) {
  cv::Mat n(size, size, CV_32F);
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x) n.at<float>(y, x) = static_cast<float>(rng.normal());
  cv::Mat s;
  cv::GaussianBlur(n, s, cv::Size(0, 0), sigma, sigma, cv::BORDER_REFLECT);
  cv::Scalar mean, std;
  cv::meanStdDev(s, mean, std);
  return (s - mean[0]) / std::max(1e-12, std[0]);
}

// The gold film's grain: smoothed noise at 0.6, 1.5, 4 and 12 texels, unit std.
cv::Mat multiScaleGrain(int size, Stream& rng) {
  cv::Mat g = cv::Mat::zeros(size, size, CV_32F);
  for (double sigma : {0.6, 1.5, 4.0, 12.0}) g += smoothNoise(size, sigma, rng);
  cv::Scalar mean, std;
  cv::meanStdDev(g, mean, std);
  return (g - mean[0]) / std[0];
}

cv::Mat toGrey8(const cv::Mat& f) {  // f in grey levels 0..255
  cv::Mat out;
  f.convertTo(out, CV_8U);  // rounds and saturates
  return out;
}

}  // namespace

cv::Mat makeLowContrastTexture(int size, uint64_t seed) {
  Stream rng(seed);
  return toGrey8(128.0 + 8.0 * multiScaleGrain(size, rng));
}

cv::Mat makeSparseParticlesTexture(int size, uint64_t seed) {
  Stream rng(seed);
  cv::Mat f = 80.0 + 2.5 * smoothNoise(size, 1.0, rng);
  // Particles until 6 % of the area is covered; overlaps are allowed (they only merge).
  cv::Mat cover = cv::Mat::zeros(size, size, CV_8U);
  const double target = 0.06 * size * size;
  double drawn = 0;
  while (drawn < target) {
    const double r = 2.0 + 6.0 * rng.uniform() * rng.uniform();  // more small ones than large
    // y first: the order GCC gave the two arguments when data/textures/sparse.png was made (a call's
    // arguments are unsequenced, and Clang goes the other way).
    const double cy = rng.uniform(), cx = rng.uniform();
    const cv::Point c(static_cast<int>(cx * size), static_cast<int>(cy * size));
    cv::circle(cover, c, static_cast<int>(std::lround(r)), cv::Scalar(255), cv::FILLED, cv::LINE_8);
    drawn += M_PI * r * r;
  }
  cv::Mat soft;
  cover.convertTo(soft, CV_32F, 1.0 / 255);
  cv::GaussianBlur(soft, soft, cv::Size(0, 0), 0.7);  // anti-aliased rims
  f += soft * 120.0;
  return toGrey8(f);
}

cv::Mat makeGratingTexture(int size, double period, uint64_t seed) {
  Stream rng(seed);
  cv::Mat f = 128.0 + 2.5 * smoothNoise(size, 1.0, rng);
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x)
      f.at<float>(y, x) += static_cast<float>(60.0 * std::sin(2 * M_PI * (x + 0.5) / period));
  return toGrey8(f);
}

cv::Mat makeSmoothRegionsTexture(int size, uint64_t seed) {
  Stream rng(seed);
  // Regions: the nearest of 40 random sites (a Voronoi partition), each a constant grey.
  const int n = 40;
  std::vector<cv::Point2d> sites(n);
  std::vector<double> grey(n);
  for (int k = 0; k < n; ++k) {
    sites[k] = {rng.uniform() * size, rng.uniform() * size};
    grey[k] = 50.0 + 150.0 * rng.uniform();
  }
  cv::Mat f(size, size, CV_32F);
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x) {
      int best = 0;
      double d_best = 1e300;
      for (int k = 0; k < n; ++k) {
        const double dx = x - sites[k].x, dy = y - sites[k].y, d = dx * dx + dy * dy;
        if (d < d_best) d_best = d, best = k;
      }
      f.at<float>(y, x) = static_cast<float>(grey[best]);
    }
  cv::GaussianBlur(f, f, cv::Size(0, 0), 12.0, 12.0, cv::BORDER_REFLECT);  // soft edges
  f += 2.5 * smoothNoise(size, 1.0, rng);
  return toGrey8(f);
}

cv::Mat generateBankTexture(const std::string& name) {
  if (name == "low_contrast") return makeLowContrastTexture(kSyntheticSize, 101);
  if (name == "sparse") return makeSparseParticlesTexture(kSyntheticSize, 102);
  if (name == "grating") return makeGratingTexture(kSyntheticSize, 16.0, 103);
  if (name == "smooth_regions") return makeSmoothRegionsTexture(kSyntheticSize, 104);
  throw Error("generateBankTexture: no synthetic bank texture '" + name + "'");
}

const std::vector<BankTexture>& textureBank() {
  const std::string data = std::string(SEMVS_TEST_DATA_DIR) + "/textures/";
  static const std::vector<BankTexture> bank = {
      {"gold", data + "gold.png", 60e-9, false},
      {"solvay", kVispImages + "Solvay/Solvay_conference_1927_Version2_2126x1463.png", 120e-9, true},
      {"klimt", kVispImages + "Klimt/Klimt.pgm", 400e-9, true},
      {"low_contrast", data + "low_contrast.png", kSyntheticPixel, false},
      {"sparse", data + "sparse.png", kSyntheticPixel, false},
      {"grating", data + "grating.png", kSyntheticPixel, false},
      {"smooth_regions", data + "smooth_regions.png", kSyntheticPixel, false},
  };
  return bank;
}

const BankTexture& bankTexture(const std::string& name) {
  for (const BankTexture& t : textureBank())
    if (t.name == name) return t;
  throw Error("bankTexture: no texture '" + name + "' in the bank (data/textures/README.md)");
}

Scene withBankTexture(Scene scene, const std::string& name) {
  const BankTexture& t = bankTexture(name);
  scene.sample.texture = t.path;
  scene.sample.texture_pixel_size = t.pixel_size;
  return scene;
}

}  // namespace semvs::test
