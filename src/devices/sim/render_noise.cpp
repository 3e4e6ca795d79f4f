#include "render_noise.hpp"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>

namespace semvs {
namespace {

constexpr int kTableBits = 12;
constexpr int kTableSize = 1 << kTableBits;

uint64_t splitmix64(uint64_t* x) {
  uint64_t z = (*x += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// Inverse of the standard normal CDF by Newton on erfc (the table is built once).
double inverseNormal(double p) {
  double x = 0;
  for (int i = 0; i < 60; ++i) {
    const double cdf = 0.5 * std::erfc(-x / std::sqrt(2.0));
    const double pdf = std::exp(-0.5 * x * x) / std::sqrt(2 * M_PI);
    const double step = (cdf - p) / std::max(pdf, 1e-300);
    x -= std::clamp(step, -1.0, 1.0);
    if (std::abs(step) < 1e-14) break;
  }
  return x;
}

inline uint64_t rotl(uint64_t x, int k) {
  return (x << k) | (x >> (64 - k));
}

}  // namespace

ScanNoise::ScanNoise(uint64_t seed) {
  uint64_t x = seed;
  for (auto& w : s_) w = splitmix64(&x);
  table_.resize(kTableSize);
  double m2 = 0;
  for (int i = 0; i < kTableSize; ++i) {
    table_[i] = static_cast<float>(inverseNormal((i + 0.5) / kTableSize));
    m2 += static_cast<double>(table_[i]) * table_[i];
  }
  // The table truncates the tails at 3.5 sigma; rescale so that its variance is exactly 1.
  const float scale = static_cast<float>(1.0 / std::sqrt(m2 / kTableSize));
  for (float& v : table_) v *= scale;
}

uint64_t ScanNoise::next() {
  const uint64_t result = s_[0] + s_[3];
  const uint64_t t = s_[1] << 17;
  s_[2] ^= s_[0];
  s_[3] ^= s_[1];
  s_[1] ^= s_[2];
  s_[0] ^= s_[3];
  s_[2] ^= t;
  s_[3] = rotl(s_[3], 45);
  return result;
}

double ScanNoise::gaussian() {
  return table_[next() >> (64 - kTableBits)];
}

void ScanNoise::apply(const cv::Mat& clean, double std, double f, vpImage<unsigned char>* out) {
  const int w = clean.cols, h = clean.rows;
  if (out->getWidth() != static_cast<unsigned>(w) || out->getHeight() != static_cast<unsigned>(h))
    out->resize(static_cast<unsigned>(h), static_cast<unsigned>(w));
  f = std::clamp(f, 0.0, 1.0);
  const float* table = table_.data();
  n_.resize(static_cast<size_t>(w) + 5);
  float* n = n_.data();
  // std(g) = sa + sb g: linear in the signal, so that this loop vectorizes (a per-pixel sqrt or table
  // lookup made it three to four times slower); sa + sb 127.5 = sqrt(std^2 - 1/12).
  const double s_mid = std::sqrt(std::max(0.0, std * std - (std > 0 ? 1.0 / 12.0 : 0.0)));
  const float sa = static_cast<float>(s_mid * (1 - f)), sb = static_cast<float>(s_mid * f / 127.5);
  for (int v = 0; v < h; ++v) {
    // Draw (five 12-bit table indices per 60 bits), then arithmetic passes that vectorize.
    for (int u = 0; u < w; u += 5) {
      const uint64_t bits = next() >> 4;  // xoshiro256+'s lowest bits are its weakest
      n[u] = table[bits & 4095];
      n[u + 1] = table[(bits >> 12) & 4095];
      n[u + 2] = table[(bits >> 24) & 4095];
      n[u + 3] = table[(bits >> 36) & 4095];
      n[u + 4] = table[(bits >> 48) & 4095];
    }
    const float* c = clean.ptr<float>(v);
    unsigned char* o = out->bitmap + static_cast<size_t>(v) * w;
    for (int u = 0; u < w; ++u) {
      const float g = std::min(std::max(c[u], 0.0f), 255.0f);
      n[u] = c[u] + (sa + sb * g) * n[u];
    }
    // OpenCV's saturating conversion (round to nearest) is SIMD; a scalar float -> uchar loop is not.
    cv::Mat row8(1, w, CV_8U, o);
    cv::Mat(1, w, CV_32F, n).convertTo(row8, CV_8U);
  }
}

}  // namespace semvs
