#include "render_plane.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <sstream>

namespace semvs {

namespace {
// NaN (a pixel scale so large that px * py overflows) renders as no blur, anything past the cap as the cap,
// so that the kernel radius and the grids derived from it stay small integers.
double boundedSigma(double sigma) {
  return sigma >= 0 ? std::min(sigma, PlaneRenderer::kMaxSigmaPixels) : 0.0;
}
}  // namespace

CameraModel RenderGeometry::defaultCamera() {
  CameraModel c;
  c.px = c.py = 8.97e6;
  c.u0 = 511.5, c.v0 = 383.5;
  c.width = 1024, c.height = 768;
  return c;
}

void RenderGeometry::validate() const {
  camera.validate();
  if (!camera.distortion.isZero()) {
    std::ostringstream os;
    os << "RenderGeometry.camera.distortion: the renderer does not apply a distortion, expected none, got "
       << camera.toString();
    throw Error(os.str());
  }
  beam.validate();
  if (!std::isfinite(camera_z)) throw Error("RenderGeometry.camera_z: must be finite");
  if (!std::isfinite(focus_z)) throw Error("RenderGeometry.focus_z: must be finite");
}

// Pixel (u, v, 1) -> homogeneous sample coordinates (a, b, w) by S; the plane point's depth is
// zc + (z0 + za a + zb b) with (a, b) = (a / w, b / w). For parallel projection S's last row is (0, 0, 1).
struct PlaneRenderer::Map {
  bool valid = false;
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  double z0 = 0, za = 0, zb = 0;

  Map(const RenderGeometry& g, const vpHomogeneousMatrix& cMs) {
    g.validate();
    const CameraModel& c = g.camera;
    const Eigen::Vector3d ex(cMs[0][0], cMs[1][0], cMs[2][0]), ey(cMs[0][1], cMs[1][1], cMs[2][1]);
    const Eigen::Vector3d o(cMs[0][3], cMs[1][3], cMs[2][3]);
    za = ex.z();
    zb = ey.z();
    if (c.kind == CameraModelKind::kParallel) {
      Eigen::Matrix2d A;
      A << ex.x(), ey.x(), ex.y(), ey.y();
      if (std::abs(A.determinant()) < 1e-9) return;
      const Eigen::Matrix2d Ai = A.inverse();
      // (X, Y) = ((u - u0) / px, (v - v0) / py); (a, b) = Ai ((X, Y) - o.xy)
      Eigen::Matrix3d P;
      P << 1 / c.px, 0, -c.u0 / c.px - o.x(), 0, 1 / c.py, -c.v0 / c.py - o.y(), 0, 0, 1;
      Eigen::Matrix3d Ah = Eigen::Matrix3d::Identity();
      Ah.topLeftCorner<2, 2>() = Ai;
      S = Ah * P;
      z0 = o.z();
    } else {
      // The camera's K on (ex, ey, o) in the camera frame: its origin at the projection centre.
      Eigen::Matrix3d K;
      K << c.px, 0, c.u0, 0, c.py, c.v0, 0, 0, 1;
      Eigen::Matrix3d B;
      B.col(0) = ex;
      B.col(1) = ey;
      B.col(2) = o - Eigen::Vector3d(0, 0, g.camera_z);
      const Eigen::Matrix3d H = K * B;
      if (std::abs(H.determinant()) < 1e-30) return;
      S = H.inverse();
      z0 = o.z();
    }
    valid = true;
  }

  // Sample coordinates of pixel (u, v); false when the line of sight misses the plane (or hits it behind
  // the projection centre).
  bool sampleAt(double u, double v, double* a, double* b) const {
    const Eigen::Vector3d h = S * Eigen::Vector3d(u, v, 1);
    if (!(h.z() > 0)) return false;
    *a = h.x() / h.z();
    *b = h.y() / h.z();
    return true;
  }
  bool depthAt(double u, double v, double* z) const {
    double a, b;
    if (!valid || !sampleAt(u, v, &a, &b)) return false;
    *z = z0 + za * a + zb * b;
    return true;
  }
};

bool PlaneRenderer::depthAt(const RenderGeometry& g, const vpHomogeneousMatrix& cMs, double u, double v,
                            double* cZ) {
  return Map(g, cMs).depthAt(u, v, cZ);
}

void PlaneRenderer::varianceKernel(double variance, std::vector<float>* kernel) {
  kernel->clear();
  variance = variance >= 0 ? std::min(variance, kMaxSigmaPixels * kMaxSigmaPixels) : 0.0;
  if (variance < 0.4) {
    const float w = static_cast<float>(std::max(0.0, variance) / 2);
    kernel->assign({w, 1 - 2 * w, w});
    return;
  }
  const int radius = static_cast<int>(std::ceil(3.5 * std::sqrt(variance))) + 1;
  auto discreteVariance = [radius](double s, std::vector<double>* w) {
    w->resize(2 * radius + 1);
    double sum = 0, m2 = 0;
    for (int i = -radius; i <= radius; ++i) {
      const double x = std::exp(-0.5 * i * i / (s * s));
      (*w)[i + radius] = x;
      sum += x;
      m2 += x * i * i;
    }
    return m2 / sum;
  };
  // The sampled Gaussian's variance is below s^2 for s < 1 and equal above: bisection on s.
  std::vector<double> w;
  double lo = 0.3, hi = std::sqrt(variance) + 0.5;
  for (int it = 0; it < 50; ++it) {
    const double mid = 0.5 * (lo + hi);
    (discreteVariance(mid, &w) < variance ? lo : hi) = mid;
  }
  discreteVariance(0.5 * (lo + hi), &w);
  double sum = 0;
  for (double x : w) sum += x;
  for (double x : w) kernel->push_back(static_cast<float>(x / sum));
}

void PlaneRenderer::gaussianTransferKernel(double variance, std::vector<float>* kernel) {
  // k_n = integral over |f| <= 1/2 of exp(-2 pi^2 v f^2) cos(2 pi f n): the Gaussian's transfer function
  // inside the band the pixel grid carries, truncated at +-kRadius taps (the L2-closest kernel of that
  // size), by the midpoint rule.
  constexpr int kRadius = 4, kSteps = 256;
  variance = std::clamp(variance, 0.0, 0.4);
  std::vector<double> k(kRadius + 1, 0.0);
  for (int s = 0; s < kSteps; ++s) {
    const double f = (s + 0.5) / kSteps * 0.5;
    const double h = std::exp(-2 * M_PI * M_PI * variance * f * f) / kSteps;  // df = 1 / (2 kSteps), x2
    for (int n = 0; n <= kRadius; ++n) k[n] += h * std::cos(2 * M_PI * f * n);
  }
  double sum = k[0];
  for (int n = 1; n <= kRadius; ++n) sum += 2 * k[n];
  kernel->assign(2 * kRadius + 1, 0.0f);
  for (int n = -kRadius; n <= kRadius; ++n) (*kernel)[n + kRadius] = static_cast<float>(k[std::abs(n)] / sum);
}

namespace {
// The discrete box weights `k` (texel spacing, box `w` texels wide) are the texel's square convolved with
// the pixel's box, sampled: they blur more than the box (by about a texel's square, 1/12 texel^2), or less
// when the box is narrower than a texel. The difference as a Gaussian variance (pixels^2, negative when
// they blur less), fitted to the ratio of their transfer function to the box's, ln(D / sinc) =
// -2 pi^2 e f^2, by least squares over 0.02 to 0.4 cycles per pixel (the band the frames carry).
double boxExcessVariance(const std::vector<float>& k, double w) {
  const int r = static_cast<int>(k.size() / 2);
  double sf4 = 0, sf2l = 0;
  for (double f = 0.02; f <= 0.4; f += 0.02) {
    double d = 0;
    for (int i = -r; i <= r; ++i) d += k[i + r] * std::cos(2 * M_PI * f / w * i);
    const double box = std::sin(M_PI * f) / (M_PI * f);
    if (!(d > 0) || f / w > 0.5) break;
    sf4 += f * f * f * f;
    sf2l += f * f * std::log(d / box);
  }
  return sf4 > 0 ? -sf2l / sf4 / (2 * M_PI * M_PI) : 0.0;
}

// Weights of texels under a box of width w texels centred on a texel: the overlap of [i - 1/2, i + 1/2]
// with [-w/2, w/2].
std::vector<float> overlapWeights(double w) {
  const int r = static_cast<int>(std::ceil(w / 2 - 0.5));
  std::vector<float> k(2 * r + 1);
  for (int i = -r; i <= r; ++i)
    k[i + r] = static_cast<float>(std::max(0.0, std::min(i + 0.5, w / 2) - std::max(i - 0.5, -w / 2)) / w);
  return k;
}

// Texel weights for the pixel's box of w texels. The overlap of each texel's square with the box blurs by
// about a texel's square more than the box (0.05 px^2 for texels of half a pixel, more than the beam's own
// 0.045 px^2 in focus): the overlap weights of a narrower box w' are used instead, w' solved (bisection) so
// that their transfer function matches the box's (boxExcessVariance 0). When even the full box blurs less
// than the model (texels wider than about a pixel), it is kept and the beam's kernel makes up the rest.
std::vector<float> boxWeights(double w) {
  std::vector<float> k = overlapWeights(w);
  if (boxExcessVariance(k, w) <= 0) return k;
  double lo = 1e-3, hi = w;
  for (int it = 0; it < 40; ++it) {
    const double mid = 0.5 * (lo + hi);
    (boxExcessVariance(overlapWeights(mid), w) > 0 ? hi : lo) = mid;
  }
  return overlapWeights(lo);
}
}  // namespace

const cv::Mat& PlaneRenderer::boxLevel(const TexturePyramid& tex, double pixel, int* level) {
  if (box_texture_ != &tex || std::abs(box_pixel_ - pixel) > 1e-9 * pixel) {
    // The finest level on which the box spans at most 32 texels.
    int b = 0;
    while (b + 1 < tex.numLevels() && pixel / tex.texel(b) > 32) ++b;
    const double w = pixel / tex.texel(b);
    std::vector<float> k = boxWeights(w);
    box_excess_variance_ = boxExcessVariance(k, w);
    const cv::Mat kern(1, static_cast<int>(k.size()), CV_32F, k.data());
    // Kept as 8 bits (rounded): a frame in focus renders in about half the time (measured 2.7-4.5 ms
    // against 7.3 ms in float), and 1/255 steps are below the 8-bit output's own (an edge moves by at most
    // 1/500 px).
    cv::Mat f;
    cv::sepFilter2D(tex.levels[b], f, CV_32F, kern, kern, cv::Point(-1, -1), 0, cv::BORDER_REPLICATE);
    f.convertTo(box_level_, CV_8U, 255.0);
    box_texture_ = &tex;
    box_pixel_ = pixel;
    box_level_index_ = b;
  }
  *level = box_level_index_;
  return box_level_;
}

void PlaneRenderer::renderUniform(const TexturePyramid& tex, const RenderGeometry& g, const Map& map,
                                  double sigma, int row0, int row1, int col0, int col1, cv::Mat* dst,
                                  double gain, double offset) {
  sigma = boundedSigma(sigma);
  const double p = g.beam.pixel_size;
  // Total variance with the pixel's box taken as a Gaussian of the same variance (1/12 px^2).
  const double total = sigma * sigma + 1.0 / 12.0;
  const double ts = std::sqrt(total);
  const int j = ts < 2 ? 0 : ts < 4 ? 1 : ts < 8 ? 2 : 3;
  const int F = 1 << j;
  const double up_variance = j > 0 ? F * F / 6.0 : 0.0;
  const double budget = (total - up_variance) * p * p;  // m^2 left for the level and the kernel
  int k = 0;
  for (int kk = 1; kk < tex.numLevels(); ++kk)
    if (tex.variance(kk) <= budget && tex.texel(kk) <= 1.5 * F * p) k = kk;
  const cv::Mat* source = j == 0 ? &tex.levels8[k] : &tex.levels[k];
  double residual = std::max(0.0, budget - tex.variance(k)) / (F * p * F * p);
  bool near_focus = false;
  if (j == 0 && k == 0) {
    // Near focus: the exact box, then the beam, less what the box's discrete weights add beyond the box.
    source = &boxLevel(tex, p, &k);
    residual = std::max(0.0, sigma * sigma - tex.variance(k) / (p * p) - box_excess_variance_);
    near_focus = residual < 0.4;
  }
  if (near_focus)
    gaussianTransferKernel(residual, &kernel_);
  else
    varianceKernel(residual, &kernel_);
  const int R = static_cast<int>(kernel_.size() / 2);

  // Low-resolution grid: low pixel (i, l) is centred on full-resolution pixel
  // (F (i + lc0) + (F - 1) / 2, F (l + lr0) + (F - 1) / 2), as cv::resize's INTER_LINEAR expects; margins
  // for the kernel and the interpolation.
  const int lr0 = static_cast<int>(std::floor((row0 + 0.5) / F - 0.5)) - R - 1;
  const int lr1 = static_cast<int>(std::floor((row1 - 0.5) / F - 0.5)) + R + 3;
  const int lc0 = static_cast<int>(std::floor((col0 + 0.5) / F - 0.5)) - R - 1;
  const int lc1 = static_cast<int>(std::floor((col1 - 0.5) / F - 0.5)) + R + 3;
  const int lw = lc1 - lc0;
  const int lh = lr1 - lr0;
  Eigen::Matrix3d G;
  G << F, 0, F * lc0 + (F - 1) / 2.0, 0, F, F * lr0 + (F - 1) / 2.0, 0, 0, 1;
  const double t = tex.texel(k);
  Eigen::Matrix3d T;
  T << 1 / t, 0, -tex.x0 / t, 0, -1 / t, tex.y0 / t, 0, 0, 1;
  const Eigen::Matrix3d M = T * map.S * G;
  const bool eight_bit = source->depth() == CV_8U;
  const cv::Scalar bg(eight_bit ? 255 * tex.background : tex.background);
  if (g.camera.kind == CameraModelKind::kParallel) {
    const cv::Matx23d A(M(0, 0), M(0, 1), M(0, 2), M(1, 0), M(1, 1), M(1, 2));
    cv::warpAffine(*source, low_, A, cv::Size(lw, lh), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                   cv::BORDER_CONSTANT, bg);
  } else {
    const cv::Matx33d H(M(0, 0), M(0, 1), M(0, 2), M(1, 0), M(1, 1), M(1, 2), M(2, 0), M(2, 1), M(2, 2));
    cv::warpPerspective(*source, low_, H, cv::Size(lw, lh), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                        cv::BORDER_CONSTANT, bg);
  }
  const double unit = eight_bit ? 1.0 / 255.0 : 1.0;
  const cv::Rect out_rect(col0, row0, col1 - col0, row1 - row0);
  cv::Mat o = (*dst)(out_rect);
  if (F == 1) {
    // Filter straight into the output, gain and offset folded into the kernel: the filter reads the margin
    // rows and columns around the ROI from low_ itself (OpenCV filters see outside a ROI unless told
    // BORDER_ISOLATED).
    kernel_x_.resize(kernel_.size());
    for (size_t i = 0; i < kernel_.size(); ++i) kernel_x_[i] = static_cast<float>(kernel_[i] * gain * unit);
    const cv::Mat kx(1, static_cast<int>(kernel_x_.size()), CV_32F, kernel_x_.data());
    const cv::Mat ky(1, static_cast<int>(kernel_.size()), CV_32F, kernel_.data());
    cv::sepFilter2D(low_(cv::Rect(col0 - lc0, row0 - lr0, col1 - col0, row1 - row0)), o, CV_32F, kx, ky,
                    cv::Point(-1, -1), offset, cv::BORDER_REPLICATE);
  } else {
    const cv::Mat kern(1, static_cast<int>(kernel_.size()), CV_32F, kernel_.data());
    cv::sepFilter2D(low_, blurred_, CV_32F, kern, kern, cv::Point(-1, -1), 0, cv::BORDER_REPLICATE);
    cv::resize(blurred_, up_, cv::Size(lw * F, lh * F), 0, 0, cv::INTER_LINEAR);
    up_(cv::Rect(col0 - F * lc0, row0 - F * lr0, col1 - col0, row1 - row0))
        .convertTo(o, CV_32F, gain * unit, offset);
  }
}

void PlaneRenderer::render(const TexturePyramid& tex, const RenderGeometry& g, const vpHomogeneousMatrix& cMs,
                           int row0, int row1, cv::Mat* out, double gain, double offset) {
  const int W = g.width(), H = g.height();
  if (out->rows != H || out->cols != W || out->type() != CV_32F) out->create(H, W, CV_32F);
  row0 = std::clamp(row0, 0, H);
  row1 = std::clamp(row1, row0, H);
  if (row1 == row0) return;
  const Map map(g, cMs);
  if (!map.valid) {
    (*out)(cv::Rect(0, row0, W, row1 - row0)).setTo(gain * tex.background + offset);
    return;
  }
  // Sigma over the region, on a coarse grid first: most frames are frontal and need one render.
  double smin = 1e300, smax = 0;
  for (int v = row0;; v = std::min(v + 32, row1 - 1)) {
    for (int u = 0;; u = std::min(u + 32, W - 1)) {
      double z;
      if (map.depthAt(u, v, &z)) {
        const double s = g.beam.sigmaPixels(z - g.focus_z);
        smin = std::min(smin, s);
        smax = std::max(smax, s);
      }
      if (u == W - 1) break;
    }
    if (v == row1 - 1) break;
  }
  if (smax == 0) {  // no pixel sees the plane
    (*out)(cv::Rect(0, row0, W, row1 - row0)).setTo(gain * tex.background + offset);
    return;
  }
  smin = boundedSigma(smin);
  smax = boundedSigma(smax);
  if (smax - smin <= 0.005 + 0.01 * smin) {
    renderUniform(tex, g, map, 0.5 * (smin + smax), row0, row1, 0, W, out, gain, offset);
    return;
  }

  // A tilted plane: the exact blur per pixel, a ladder of uniform renders, a blend linear in variance. The
  // map holds each pixel's variance (px^2), which is all the blend needs: no square root per pixel.
  variance_map_.create(H, W, CV_32F);
  double vmin = 1e300, vmax = 0;
  std::vector<float> row_min(row1 - row0), row_max(row1 - row0);
  std::vector<float> col_min(W, 1e30f), col_max(W, 0.0f);
  // Homogeneous sample coordinates are affine in u along a row: step them instead of a matrix product
  // per pixel.
  const double c0 = map.S(0, 0), c1 = map.S(1, 0), c2 = map.S(2, 0);
  const double k2a = 2 * g.beam.alpha, sigma_pixel = kFwhmToSigma * g.beam.pixel_size;
  const double scale2 = 1 / (sigma_pixel * sigma_pixel),
               d0sq = g.beam.probe_size * g.beam.probe_size * scale2;
  const float focus_variance = static_cast<float>(g.beam.sigmaPixels(0) * g.beam.sigmaPixels(0));
  for (int v = row0; v < row1; ++v) {
    float* s = variance_map_.ptr<float>(v);
    float lo = 1e30f, hi = 0;
    double ha = map.S(0, 1) * v + map.S(0, 2), hb = map.S(1, 1) * v + map.S(1, 2),
           hw = map.S(2, 1) * v + map.S(2, 2);
    for (int u = 0; u < W; ++u, ha += c0, hb += c1, hw += c2) {
      if (!(hw > 0)) {
        s[u] = -1.0f;
        continue;
      }
      const double dz = (map.z0 + (map.za * ha + map.zb * hb) / hw - g.focus_z) * k2a;
      s[u] = static_cast<float>(d0sq + dz * dz * scale2);
      lo = std::min(lo, s[u]);
      hi = std::max(hi, s[u]);
      col_min[u] = std::min(col_min[u], s[u]);
      col_max[u] = std::max(col_max[u], s[u]);
    }
    if (hi == 0) lo = hi = focus_variance;
    row_min[v - row0] = lo;
    row_max[v - row0] = hi;
    vmin = std::min<double>(vmin, lo);
    vmax = std::max<double>(vmax, hi);
  }
  smin = std::max(boundedSigma(std::sqrt(vmin)), 1e-3);  // the ladder's ratio smax / smin must be finite
  smax = std::max(boundedSigma(std::sqrt(vmax)), smin);
  const int n = std::max(1, static_cast<int>(std::ceil(std::log(smax / smin) / std::log(std::sqrt(2.0)))));
  std::vector<double> levels(n + 1);
  for (int i = 0; i <= n; ++i) levels[i] = smin * std::pow(smax / smin, static_cast<double>(i) / n);
  levels[n] = smax;
  if (static_cast<int>(ladder_.size()) < n + 1) ladder_.resize(n + 1);
  for (int i = 0; i <= n; ++i) {
    const double lo = levels[std::max(0, i - 1)], hi = levels[std::min(n, i + 1)];
    // Widened by a few float steps: the pixels of the extreme variances (stored as float) must fall inside
    // the first and last rungs' rectangles, or the blend reads a rung where it was not rendered.
    const double lo2 = lo * lo * (1 - 1e-5), hi2 = hi * hi * (1 + 1e-5);
    // Render level i over the rectangle of rows and columns whose sigma ranges reach (l_{i-1}, l_{i+1}).
    int first = -1, last = -1, cfirst = -1, clast = -1;
    for (int r = 0; r < row1 - row0; ++r)
      if (row_max[r] >= lo2 && row_min[r] <= hi2) {
        if (first < 0) first = r;
        last = r;
      }
    for (int u = 0; u < W; ++u)
      if (col_max[u] >= lo2 && col_min[u] <= hi2) {
        if (cfirst < 0) cfirst = u;
        clast = u;
      }
    if (first < 0 || cfirst < 0) continue;
    ladder_[i].create(H, W, CV_32F);
    renderUniform(tex, g, map, levels[i], row0 + first, row0 + last + 1, cfirst, clast + 1, &ladder_[i], 1.0,
                  0.0);
  }
  std::vector<double> var(n + 1);
  for (int i = 0; i <= n; ++i) var[i] = levels[i] * levels[i];
  std::vector<const float*> rung(n + 1);
  for (int v = row0; v < row1; ++v) {
    const float* s = variance_map_.ptr<float>(v);
    float* o = out->ptr<float>(v);
    // Rungs skipped for this region (no pixel's variance near them) are never read below.
    for (int r = 0; r <= n; ++r) rung[r] = ladder_[r].empty() ? nullptr : ladder_[r].ptr<float>(v);
    int i = 0;
    for (int u = 0; u < W; ++u) {
      if (s[u] < 0) {
        o[u] = static_cast<float>(gain * tex.background + offset);
        continue;
      }
      const double s2 = s[u];
      while (i > 0 && s2 < var[i]) --i;
      while (i < n - 1 && s2 > var[i + 1]) ++i;
      const double w = std::clamp((s2 - var[i]) / (var[i + 1] - var[i]), 0.0, 1.0);
      o[u] = static_cast<float>(gain * ((1 - w) * rung[i][u] + w * rung[i + 1][u]) + offset);
    }
  }
}

}  // namespace semvs
