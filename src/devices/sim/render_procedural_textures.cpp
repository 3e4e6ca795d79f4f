#include "render_procedural_textures.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

namespace semvs {
namespace {

constexpr double kTwoPi = 6.283185307179586;

class Rng {
 public:
  explicit Rng(uint64_t seed) : x_(seed) {}
  uint64_t next() {
    uint64_t z = (x_ += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
  double uniform() { return (next() >> 11) * (1.0 / 9007199254740992.0); }
  double uniform(double a, double b) { return a + (b - a) * uniform(); }
  double normal() {  // Box-Muller
    const double u1 = std::max(uniform(), 1e-300), u2 = uniform();
    return std::sqrt(-2 * std::log(u1)) * std::cos(kTwoPi * u2);
  }

 private:
  uint64_t x_;
};

// Zero-mean, unit-std grain: white noise smoothed at a few scales and summed.
cv::Mat grain(int size, Rng* rng, const std::vector<std::pair<double, double>>& octaves) {
  cv::Mat sum = cv::Mat::zeros(size, size, CV_32F);
  cv::Mat white(size, size, CV_32F), smooth;
  for (const auto& [sigma, weight] : octaves) {
    for (int r = 0; r < size; ++r) {
      float* p = white.ptr<float>(r);
      for (int c = 0; c < size; ++c) p[c] = static_cast<float>(rng->normal());
    }
    cv::GaussianBlur(white, smooth, cv::Size(0, 0), sigma, sigma, cv::BORDER_REFLECT);
    cv::Scalar m, s;
    cv::meanStdDev(smooth, m, s);
    sum += (smooth - m[0]) * (weight / s[0]);
  }
  cv::Scalar m, s;
  cv::meanStdDev(sum, m, s);
  return (sum - m[0]) / s[0];
}

struct Particle {
  double x, y, r;         // centre and mean radius, texels
  double e, phi;          // ellipticity (axis ratio) and orientation
  double a2, p2, a3, p3;  // rim harmonics
  double base, edge;      // grey at the centre and extra brightness at the rim
};

// Radius of the particle's rim in direction theta (from the centre, in the particle's own frame).
double rimRadius(const Particle& p, double theta) {
  const double c = std::cos(theta - p.phi), s = std::sin(theta - p.phi);
  const double ellipse = p.r / std::sqrt(c * c + (s / p.e) * (s / p.e)) * std::sqrt(p.e);
  return ellipse * (1 + p.a2 * std::cos(2 * theta + p.p2) + p.a3 * std::cos(3 * theta + p.p3));
}

}  // namespace

cv::Mat makeGoldOnCarbonTexture(int size, uint64_t seed) {
  if (size < 64 || size > 8192)
    throw Error("makeGoldOnCarbonTexture: size must be in [64, 8192], got " + std::to_string(size));
  Rng rng(seed);
  const cv::Mat carbon_grain = grain(size, &rng, {{0.6, 1.0}, {1.5, 0.8}, {4.0, 0.5}, {12.0, 0.35}});
  const cv::Mat gold_grain = grain(size, &rng, {{0.8, 1.0}, {2.0, 0.5}});
  cv::Mat img = 0.27 + 0.045 * carbon_grain;

  // Particles, largest first so that the small ones fill the gaps; a coarse grid of cells rejects overlaps.
  const double area_target = 0.25 * size * size;
  std::vector<Particle> particles;
  double area = 0;
  const int cell = 32;
  const int ncell = (size + cell - 1) / cell;
  std::vector<std::vector<int>> grid(static_cast<size_t>(ncell) * ncell);
  std::vector<double> radii;
  while (area < area_target) {
    const bool big = rng.uniform() < 0.3;
    const double r = std::clamp((big ? 8.0 : 2.5) * std::exp((big ? 0.5 : 0.6) * rng.normal()), 1.0, 30.0);
    radii.push_back(r);
    area += kTwoPi / 2 * r * r;
  }
  std::sort(radii.rbegin(), radii.rend());
  area = 0;
  for (double r : radii) {
    for (int attempt = 0; attempt < 30; ++attempt) {
      Particle p{rng.uniform(0, size),    rng.uniform(0, size),   r,
                 rng.uniform(0.75, 1.0),  rng.uniform(0, kTwoPi), rng.uniform(0, 0.06),
                 rng.uniform(0, kTwoPi),  rng.uniform(0, 0.04),   rng.uniform(0, kTwoPi),
                 rng.uniform(0.58, 0.70), rng.uniform(0.18, 0.30)};
      const double reach = r * 1.25 + 1;
      const int cx0 = std::max(0, static_cast<int>((p.x - reach - 40) / cell));
      const int cx1 = std::min(ncell - 1, static_cast<int>((p.x + reach + 40) / cell));
      const int cy0 = std::max(0, static_cast<int>((p.y - reach - 40) / cell));
      const int cy1 = std::min(ncell - 1, static_cast<int>((p.y + reach + 40) / cell));
      bool free = true;
      for (int cy = cy0; cy <= cy1 && free; ++cy)
        for (int cx = cx0; cx <= cx1 && free; ++cx)
          for (int q : grid[cy * ncell + cx]) {
            const Particle& o = particles[q];
            if (std::hypot(o.x - p.x, o.y - p.y) < 1.08 * (o.r + p.r) + 1.0) {
              free = false;
              break;
            }
          }
      if (!free) continue;
      grid[std::min(ncell - 1, static_cast<int>(p.y / cell)) * ncell +
           std::min(ncell - 1, static_cast<int>(p.x / cell))]
          .push_back(static_cast<int>(particles.size()));
      particles.push_back(p);
      area += kTwoPi / 2 * r * r;
      break;
    }
  }

  // Draw each particle with 4 x 4 supersampling: coverage blends the gold over the carbon.
  constexpr int kSub = 4;
  for (const Particle& p : particles) {
    const double reach = p.r * 1.25 + 1.5;
    const int x0 = std::max(0, static_cast<int>(p.x - reach)),
              x1 = std::min(size - 1, static_cast<int>(p.x + reach));
    const int y0 = std::max(0, static_cast<int>(p.y - reach)),
              y1 = std::min(size - 1, static_cast<int>(p.y + reach));
    for (int y = y0; y <= y1; ++y) {
      float* row = img.ptr<float>(y);
      const float* gg = gold_grain.ptr<float>(y);
      for (int x = x0; x <= x1; ++x) {
        double cover = 0, grey = 0;
        for (int j = 0; j < kSub; ++j)
          for (int i = 0; i < kSub; ++i) {
            const double dx = x + (i + 0.5) / kSub - p.x, dy = y + (j + 0.5) / kSub - p.y;
            const double rho = std::hypot(dx, dy) / rimRadius(p, std::atan2(dy, dx));
            if (rho >= 1) continue;
            cover += 1;
            // Flat top, edge effect rising steeply over the outer third of the radius.
            grey += p.base + p.edge * std::pow(rho, 4) + 0.03 * gg[x];
          }
        if (cover > 0) {
          const double a = cover / (kSub * kSub);
          row[x] = static_cast<float>((1 - a) * row[x] + grey / (kSub * kSub));
        }
      }
    }
  }
  cv::Mat out;
  img.convertTo(out, CV_8U, 255.0);
  return out;
}

cv::Mat makeSquareRigTexture(int size, double square, double pitch, uint64_t seed) {
  if (size < 64 || size > 8192)
    throw Error("makeSquareRigTexture: size must be in [64, 8192], got " + std::to_string(size));
  if (!(square > 2) || !(pitch > square))
    throw Error("makeSquareRigTexture: expected 2 < square < pitch (texels), got square=" +
                std::to_string(square) + " pitch=" + std::to_string(pitch));
  Rng rng(seed);
  const cv::Mat si_grain = grain(size, &rng, {{0.7, 1.0}, {3.0, 0.4}});
  const cv::Mat au_grain = grain(size, &rng, {{0.8, 1.0}, {2.0, 0.6}});
  cv::Mat img = 0.33 + 0.015 * si_grain;
  const double c = size / 2.0;
  const int n =
      static_cast<int>(std::floor((size / 2.0 - square) / pitch));  // squares each side of the centre
  constexpr int kSub = 4;
  const double edge_width = 3.0;  // texels over which the edge effect rises
  for (int gy = -n; gy <= n; ++gy)
    for (int gx = -n; gx <= n; ++gx) {
      if (gx == 1 && gy == 1) continue;  // the orientation mark
      const double sx = c + gx * pitch - square / 2, sy = c + gy * pitch - square / 2;
      for (int y = std::max(0, static_cast<int>(sy) - 1);
           y <= std::min(size - 1, static_cast<int>(sy + square) + 1); ++y) {
        float* row = img.ptr<float>(y);
        const float* gg = au_grain.ptr<float>(y);
        for (int x = std::max(0, static_cast<int>(sx) - 1);
             x <= std::min(size - 1, static_cast<int>(sx + square) + 1); ++x) {
          double cover = 0, grey = 0;
          for (int j = 0; j < kSub; ++j)
            for (int i = 0; i < kSub; ++i) {
              const double px = x + (i + 0.5) / kSub - sx, py = y + (j + 0.5) / kSub - sy;
              if (px < 0 || py < 0 || px >= square || py >= square) continue;
              const double d = std::min(std::min(px, square - px), std::min(py, square - py));
              cover += 1;
              grey += 0.70 + 0.2 * std::exp(-d / edge_width * 2.0) + 0.02 * gg[x];
            }
          if (cover > 0) {
            const double a = cover / (kSub * kSub);
            row[x] = static_cast<float>((1 - a) * row[x] + grey / (kSub * kSub));
          }
        }
      }
    }
  cv::Mat out;
  img.convertTo(out, CV_8U, 255.0);
  return out;
}

}  // namespace semvs
