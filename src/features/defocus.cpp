#include "semvs/features/defocus.hpp"

#include "semvs/core/status.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#endif

namespace semvs {

void BeamModel::validate() const {
  if (!(alpha > 0)) throw Error("BeamModel.alpha: must be positive");
  if (!(probe_size >= 0)) throw Error("BeamModel.probe_size: must be >= 0");
  if (!(pixel_size > 0)) throw Error("BeamModel.pixel_size: must be positive");
}

double BeamModel::diameter(double f) const {
  const double c = 2 * alpha * f;
  return std::sqrt(probe_size * probe_size + c * c);
}

double BeamModel::sigmaPixels(double f) const {
  return diameter(f) / (kFwhmToSigma * pixel_size);
}

double BeamModel::dSigmaDf(double f) const {
  const double d = diameter(f);
  if (d <= 0) return 0;
  return 4 * alpha * alpha * f / d / (kFwhmToSigma * pixel_size);
}

double BeamModel::wobbleVarianceSlope(double delta) const {
  const double s = kFwhmToSigma * pixel_size;
  return 16 * alpha * alpha * delta / (s * s);
}

namespace {

// Not under ThreadSanitizer: the ifunc resolver would run, instrumented, before the sanitizer is set up.
#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__) && !defined(__SANITIZE_THREAD__)
#define SEMVS_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define SEMVS_CLONES
#endif

// One row's sum of the squared central differences. Built for AVX2 as well as the baseline, the loader
// picking the clone the CPU runs (GCC function multi-versioning): the servo's depth feature runs it over
// every pixel of every level-0 frame.
// 8-bit frames in integers: the differences fit 16 bits and a row's sum of their squares 31 (2 x 255^2 x
// 16384 < 2^31), so the sum is exact. GCC 12 does not find the 16-bit multiply-add here, so the AVX2 clone
// is written out (16 pixels per step) and chosen at run time.
std::int32_t gradientEnergyRowScalar(const unsigned char* p, std::ptrdiff_t s, int j, int w) {
  std::int32_t acc = 0;
  for (; j < w; ++j) {
    const int ax = p[j + 1] - p[j - 1], ay = p[j + s] - p[j - s];
    acc += ax * ax + ay * ay;
  }
  return acc;
}
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define SEMVS_LOAD16(q) _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(q)))
__attribute__((target("avx2"))) std::int32_t gradientEnergyRowAvx2(const unsigned char* p, std::ptrdiff_t s,
                                                                   int w) {
  __m256i acc = _mm256_setzero_si256();
  int j = 0;
  for (; j + 16 <= w; j += 16) {
    const __m256i ax = _mm256_sub_epi16(SEMVS_LOAD16(p + j + 1), SEMVS_LOAD16(p + j - 1));
    const __m256i ay = _mm256_sub_epi16(SEMVS_LOAD16(p + j + s), SEMVS_LOAD16(p + j - s));
    acc = _mm256_add_epi32(acc, _mm256_add_epi32(_mm256_madd_epi16(ax, ax), _mm256_madd_epi16(ay, ay)));
  }
  __m128i h = _mm_add_epi32(_mm256_castsi256_si128(acc), _mm256_extracti128_si256(acc, 1));
  h = _mm_add_epi32(h, _mm_shuffle_epi32(h, 0x4e));
  h = _mm_add_epi32(h, _mm_shuffle_epi32(h, 0xb1));
  return _mm_cvtsi128_si32(h) + gradientEnergyRowScalar(p, s, j, w);
}
#undef SEMVS_LOAD16
// Asked once, on first use (not in a static initializer, which could run before the CPU model is read).
bool hasAvx2() {
  static const bool yes = (__builtin_cpu_init(), __builtin_cpu_supports("avx2"));
  return yes;
}
#endif
double gradientEnergyRow(const unsigned char* p, std::ptrdiff_t s, int w) {
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
  if (hasAvx2()) return 0.25 * gradientEnergyRowAvx2(p, s, w);  // a quarter: central differences are halves
#endif
  return 0.25 * gradientEnergyRowScalar(p, s, 0, w);
}
// Float frames in single precision (at most a few thousand terms per row).
SEMVS_CLONES double gradientEnergyRow(const float* p, std::ptrdiff_t s, int w) {
  float acc = 0;
#pragma omp simd reduction(+ : acc)
  for (int j = 0; j < w; ++j) {
    const float ax = 0.5f * (p[j + 1] - p[j - 1]), ay = 0.5f * (p[j + s] - p[j - s]);
    acc += ax * ax + ay * ay;
  }
  return acc;
}

template <class T>
DefocusMeasures gradientEnergyImpl(const cv::Mat& image, const cv::Rect& r) {
  const auto s = static_cast<std::ptrdiff_t>(image.step1());
  double g = 0;  // the rows' sums, summed in double
  for (int i = r.y; i < r.y + r.height; ++i) g += gradientEnergyRow(image.ptr<T>(i) + r.x, s, r.width);
  DefocusMeasures m;
  m.count = static_cast<long>(r.area());
  m.gradient_energy = g / static_cast<double>(m.count);
  return m;
}

template <class T>
DefocusMeasures measureImpl(const cv::Mat& image, const cv::Rect& r) {
  // f = central-difference gradient (as G uses); dG/dvar = mean(fx L4 fx + fy L4 fy) with L4 the
  // fourth-order 5-point-per-axis Laplacian, which follows the continuous Gaussian's |k|^2 to about 1 %
  // where blurred images have their energy (the second-order 3-point Laplacian is 8 % low at k = 1).
  // Per-pixel arithmetic in single precision (as sharpness.hpp's G), row sums in double.
  const auto s = static_cast<std::ptrdiff_t>(image.step1());
  double g = 0, h = 0;
  for (int i = r.y; i < r.y + r.height; ++i) {
    const T* p = image.ptr<T>(i) + r.x;
    double gr = 0;
    float hr = 0;
#pragma omp simd reduction(+ : gr, hr)
    for (int j = 0; j < r.width; ++j) {
      auto v = [&](std::ptrdiff_t o) { return static_cast<float>(p[j + o]); };
      auto fx = [&](std::ptrdiff_t o) { return 0.5f * (v(o + 1) - v(o - 1)); };
      auto fy = [&](std::ptrdiff_t o) { return 0.5f * (v(o + s) - v(o - s)); };
      const float ax = fx(0), ay = fy(0);
      gr += static_cast<double>(ax * ax + ay * ay);
      const float lx = (-fx(-2) + 16 * fx(-1) - 60 * ax + 16 * fx(1) - fx(2) - fx(-2 * s) + 16 * fx(-s) +
                        16 * fx(s) - fx(2 * s)) *
                       (1.0f / 12);
      const float ly = (-fy(-2) + 16 * fy(-1) - 60 * ay + 16 * fy(1) - fy(2) - fy(-2 * s) + 16 * fy(-s) +
                        16 * fy(s) - fy(2 * s)) *
                       (1.0f / 12);
      hr += ax * lx + ay * ly;
    }
    g += gr, h += hr;
  }
  DefocusMeasures m;
  m.count = static_cast<long>(r.area());
  m.gradient_energy = g / static_cast<double>(m.count);
  m.dG_dvariance = h / static_cast<double>(m.count);
  return m;
}

}  // namespace

DefocusMeasures measureDefocus(const cv::Mat& image, const cv::Rect& roi, int border, bool with_slope) {
  if (image.empty() || image.channels() != 1 || (image.depth() != CV_8U && image.depth() != CV_32F))
    throw Error("measureDefocus: expected a CV_8U or CV_32F single-channel image");
  if (border < 3) throw Error("measureDefocus: border must be >= 3");
  const cv::Rect inner(border, border, image.cols - 2 * border, image.rows - 2 * border);
  const cv::Rect r = roi.area() > 0 ? (roi & inner) : inner;
  if (r.area() <= 0) throw Error("measureDefocus: the region is empty");
  if (!with_slope)
    return image.depth() == CV_8U ? gradientEnergyImpl<unsigned char>(image, r)
                                  : gradientEnergyImpl<float>(image, r);
  return image.depth() == CV_8U ? measureImpl<unsigned char>(image, r) : measureImpl<float>(image, r);
}

namespace {

inline float blockSum(const float* p, int k) {
  float acc = 0;
  for (int b = 0; b < k; ++b) acc += p[b];
  return acc;
}

// An 8-bit frame's block sums are integers below 2^24 (at most 64 x 64 x 255), exact in float whatever the
// order of the additions, so summing in integers and scaling once gives the float path's block means bit
// for bit; the column sums run along contiguous memory, which the float path's block-by-block loop does not.
SEMVS_CLONES void binEightBit(const cv::Mat& image, int k, cv::Mat* out) {
  const int W = image.cols / k, H = image.rows / k;
  const float scale = 1.0f / static_cast<float>(k * k);
  constexpr int kChunk = 1024;  // input columns per pass, a multiple of every factor (powers of two to 64)
  std::uint32_t col[kChunk];
  for (int i = 0; i < H; ++i) {
    float* o = out->ptr<float>(i);
    for (int x0 = 0; x0 < W * k; x0 += kChunk) {
      const int n = std::min(kChunk, W * k - x0);
      const unsigned char* p = image.ptr<unsigned char>(i * k) + x0;
      for (int x = 0; x < n; ++x) col[x] = p[x];
      for (int a = 1; a < k; ++a) {
        p = image.ptr<unsigned char>(i * k + a) + x0;
        for (int x = 0; x < n; ++x) col[x] += p[x];
      }
      float* ob = o + x0 / k;
      for (int j = 0; j < n / k; ++j) {
        std::uint32_t sum = 0;
        for (int b = 0; b < k; ++b) sum += col[j * k + b];
        ob[j] = scale * static_cast<float>(sum);
      }
    }
  }
}

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
// Factor 4 (the depth feature's far level from level 0), 8 outputs per step: the four rows summed in 16
// bits, each group's pairs by a multiply-add with ones, the pairs of pairs by a horizontal add, whose
// 128-bit lanes a permutation puts back in order. Bit for bit binEightBit's values (the same sums, exact,
// times the same scale).
#define SEMVS_LOAD16(q) _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(q)))
// 16 columns' four-row sums from column x
#define SEMVS_COLUMNS(x)                                                                 \
  _mm256_add_epi16(_mm256_add_epi16(SEMVS_LOAD16(r[0] + (x)), SEMVS_LOAD16(r[1] + (x))), \
                   _mm256_add_epi16(SEMVS_LOAD16(r[2] + (x)), SEMVS_LOAD16(r[3] + (x))))
__attribute__((target("avx2"))) void binFourAvx2(const cv::Mat& image, cv::Mat* out) {
  const int W = image.cols / 4, H = image.rows / 4;
  const __m256i ones = _mm256_set1_epi16(1);
  const __m256 scale = _mm256_set1_ps(1.0f / 16);
  for (int i = 0; i < H; ++i) {
    const unsigned char* r[4];
    for (int a = 0; a < 4; ++a) r[a] = image.ptr<unsigned char>(4 * i + a);
    float* o = out->ptr<float>(i);
    int j = 0;
    for (; j + 8 <= W; j += 8) {
      const __m256i lo = _mm256_madd_epi16(SEMVS_COLUMNS(4 * j), ones);
      const __m256i hi = _mm256_madd_epi16(SEMVS_COLUMNS(4 * j + 16), ones);
      const __m256i quads = _mm256_permute4x64_epi64(_mm256_hadd_epi32(lo, hi), 0xd8);
      _mm256_storeu_ps(o + j, _mm256_mul_ps(_mm256_cvtepi32_ps(quads), scale));
    }
    for (; j < W; ++j) {
      int sum = 0;
      for (int a = 0; a < 4; ++a)
        for (int b = 0; b < 4; ++b) sum += r[a][4 * j + b];
      o[j] = (1.0f / 16) * static_cast<float>(sum);
    }
  }
}
#undef SEMVS_COLUMNS
#undef SEMVS_LOAD16
#endif

// Float frames (8-bit ones have their exact integer passes above); *out already sized.
void binFloat(const cv::Mat& image, int k, cv::Mat* out) {
  const int W = out->cols, H = out->rows;
  const float scale = 1.0f / static_cast<float>(k * k);
  if (k == 2) {  // the servo's case, kept simple enough to vectorize
    for (int i = 0; i < H; ++i) {
      const float* p0 = image.ptr<float>(2 * i);
      const float* p1 = image.ptr<float>(2 * i + 1);
      float* o = out->ptr<float>(i);
      for (int j = 0; j < W; ++j) o[j] = 0.25f * (p0[2 * j] + p0[2 * j + 1] + p1[2 * j] + p1[2 * j + 1]);
    }
    return;
  }
  // Each output row: the first input row's block sums assigned, the others' added, then scaled; the same
  // order of float additions as zeroing first (0 + x is x), without the extra pass.
  for (int i = 0; i < H; ++i) {
    float* o = out->ptr<float>(i);
    for (int a = 0; a < k; ++a) {
      const float* p = image.ptr<float>(i * k + a);
      if (a == 0) {
        for (int j = 0; j < W; ++j) o[j] = blockSum(p + j * k, k);
      } else {
        for (int j = 0; j < W; ++j) o[j] += blockSum(p + j * k, k);
      }
    }
    for (int j = 0; j < W; ++j) o[j] *= scale;
  }
}

}  // namespace

void binImage(const cv::Mat& image, int levels, cv::Mat* out) {
  if (!out) throw Error("binImage: no output");
  if (image.empty() || image.channels() != 1 || (image.depth() != CV_8U && image.depth() != CV_32F))
    throw Error("binImage: expected a CV_8U or CV_32F single-channel image");
  if (levels < 0 || levels > 6) throw Error("binImage: levels must be in [0, 6]");
  const int k = 1 << levels;
  if (image.cols < k || image.rows < k) throw Error("binImage: the image is smaller than one block");
  if (out->data == image.data) throw Error("binImage: in-place binning is not supported");
  // No allocation below when *out already has the output's size and type.
  if (k == 1) return image.convertTo(*out, CV_32F);  // level 0: an exact conversion (a copy for float)
  out->create(image.rows / k, image.cols / k, CV_32F);
  if (image.depth() != CV_8U) return binFloat(image, k, out);
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
  if (k == 4 && hasAvx2()) return binFourAvx2(image, out);
#endif
  binEightBit(image, k, out);
}

double focusErrorFromWobble(const DefocusMeasures& plus, const DefocusMeasures& minus, const BeamModel& beam,
                            double delta) {
  if (!(delta > 0)) throw Error("focusErrorFromWobble: delta must be positive");
  return focusErrorFromWobble(plus.gradient_energy, minus.gradient_energy,
                              0.5 * (plus.dG_dvariance + minus.dG_dvariance), beam, delta);
}

double focusErrorFromWobble(double G_plus, double G_minus, double dG_dvariance, const BeamModel& beam,
                            double delta) {
  if (!(delta > 0)) throw Error("focusErrorFromWobble: delta must be positive");
  if (!(dG_dvariance < 0)) return std::numeric_limits<double>::quiet_NaN();
  // G+ - G- = dG/dvar (var+ - var-) = dG/dvar slope f to first order in the variance step.
  return (G_plus - G_minus) / dG_dvariance / beam.wobbleVarianceSlope(delta);
}

}  // namespace semvs

namespace semvs {

namespace {

int reflectIndex(int i, int n) {
  while (i < 0 || i >= n) i = i < 0 ? -i - 1 : 2 * n - i - 1;
  return i;
}

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
// Both smoothing passes in AVX2: o[x] = sum_i k[i] src[i][x] for x in [0, n), src[i] the tap's row (the
// column pass) or the row shifted by the tap (the row pass). Eight pixels a vector, four vectors at once
// (the adds' latency hidden), each pixel's taps summed in a register in tap order, a multiply then an add
// (no fused multiply-add): the generic passes' sums bit for bit, without their load and store of the output
// row per tap. Chosen at run time (hasAvx2).
constexpr int kAvx2MaxTaps = 64;
__attribute__((target("avx2"))) void weightedRowsAvx2(const float* const* src, const float* k, int taps,
                                                      int n, float* o) {
  int x = 0;
  for (; x + 32 <= n; x += 32) {
    __m256 a0 = _mm256_setzero_ps(), a1 = a0, a2 = a0, a3 = a0;
    for (int i = 0; i < taps; ++i) {
      const __m256 w = _mm256_set1_ps(k[i]);
      const float* q = src[i] + x;
      a0 = _mm256_add_ps(a0, _mm256_mul_ps(w, _mm256_loadu_ps(q)));
      a1 = _mm256_add_ps(a1, _mm256_mul_ps(w, _mm256_loadu_ps(q + 8)));
      a2 = _mm256_add_ps(a2, _mm256_mul_ps(w, _mm256_loadu_ps(q + 16)));
      a3 = _mm256_add_ps(a3, _mm256_mul_ps(w, _mm256_loadu_ps(q + 24)));
    }
    _mm256_storeu_ps(o + x, a0), _mm256_storeu_ps(o + x + 8, a1);
    _mm256_storeu_ps(o + x + 16, a2), _mm256_storeu_ps(o + x + 24, a3);
  }
  for (; x + 8 <= n; x += 8) {
    __m256 acc = _mm256_setzero_ps();
    for (int i = 0; i < taps; ++i)
      acc = _mm256_add_ps(acc, _mm256_mul_ps(_mm256_set1_ps(k[i]), _mm256_loadu_ps(src[i] + x)));
    _mm256_storeu_ps(o + x, acc);
  }
  for (; x < n; ++x) {
    float a = 0;
    for (int i = 0; i < taps; ++i) a += k[i] * src[i][x];
    o[x] = a;
  }
}
// A symmetric kernel (every Gaussian's) in pairs: o[x] = k[r] src[r][x] + sum_{i = 1..r} k[r - i]
// (src[r - i][x] + src[r + i][x]), summed in that order: r + 1 multiplies instead of 2r + 1.
__attribute__((target("avx2"))) inline __m256 tapPair(const float* const* src, int r, int i, int x) {
  return _mm256_add_ps(_mm256_loadu_ps(src[r - i] + x), _mm256_loadu_ps(src[r + i] + x));
}
__attribute__((target("avx2"))) void symmetricRowsAvx2(const float* const* src, const float* k, int r, int n,
                                                       float* o) {
  const __m256 wc = _mm256_set1_ps(k[r]);
  int x = 0;
  for (; x + 32 <= n; x += 32) {
    const float* c = src[r] + x;
    __m256 a0 = _mm256_mul_ps(wc, _mm256_loadu_ps(c)), a1 = _mm256_mul_ps(wc, _mm256_loadu_ps(c + 8));
    __m256 a2 = _mm256_mul_ps(wc, _mm256_loadu_ps(c + 16)), a3 = _mm256_mul_ps(wc, _mm256_loadu_ps(c + 24));
    for (int i = 1; i <= r; ++i) {
      const __m256 w = _mm256_set1_ps(k[r - i]);
      a0 = _mm256_add_ps(a0, _mm256_mul_ps(w, tapPair(src, r, i, x)));
      a1 = _mm256_add_ps(a1, _mm256_mul_ps(w, tapPair(src, r, i, x + 8)));
      a2 = _mm256_add_ps(a2, _mm256_mul_ps(w, tapPair(src, r, i, x + 16)));
      a3 = _mm256_add_ps(a3, _mm256_mul_ps(w, tapPair(src, r, i, x + 24)));
    }
    _mm256_storeu_ps(o + x, a0), _mm256_storeu_ps(o + x + 8, a1);
    _mm256_storeu_ps(o + x + 16, a2), _mm256_storeu_ps(o + x + 24, a3);
  }
  for (; x + 8 <= n; x += 8) {
    __m256 acc = _mm256_mul_ps(wc, _mm256_loadu_ps(src[r] + x));
    for (int i = 1; i <= r; ++i)
      acc = _mm256_add_ps(acc, _mm256_mul_ps(_mm256_set1_ps(k[r - i]), tapPair(src, r, i, x)));
    _mm256_storeu_ps(o + x, acc);
  }
  for (; x < n; ++x) {
    float a = k[r] * src[r][x];
    for (int i = 1; i <= r; ++i) a += k[r - i] * (src[r - i][x] + src[r + i][x]);
    o[x] = a;
  }
}
#endif

// One output row from its 2r + 1 source rows, rowOf(i) for tap i (the row shifted by the tap for the row
// pass, the tap's row for the column pass), x in [0, n): in AVX2 where the CPU has it and the kernel fits
// its pointer array, else the same sums in the same order (taps outside, pixels inside, so the inner loop
// runs along contiguous memory). No pointer array for a wider kernel: nothing is allocated for any kernel.
template <class RowOf>
void weightedRows(RowOf rowOf, const float* k, int r, bool symmetric, int n, float* o) {
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
  if (hasAvx2() && 2 * r + 1 <= kAvx2MaxTaps) {
    const float* src[kAvx2MaxTaps];
    for (int i = 0; i <= 2 * r; ++i) src[i] = rowOf(i);
    if (symmetric) return symmetricRowsAvx2(src, k, r, n, o);
    return weightedRowsAvx2(src, k, 2 * r + 1, n, o);
  }
#endif
  if (symmetric) {
    const float* c = rowOf(r);
    for (int x = 0; x < n; ++x) o[x] = k[r] * c[x];
    for (int i = 1; i <= r; ++i) {
      const float w = k[r - i], *m = rowOf(r - i), *p = rowOf(r + i);
      for (int x = 0; x < n; ++x) o[x] += w * (m[x] + p[x]);
    }
    return;
  }
  for (int x = 0; x < n; ++x) o[x] = 0;
  for (int i = 0; i <= 2 * r; ++i) {
    const float w = k[i], *p = rowOf(i);
    for (int x = 0; x < n; ++x) o[x] += w * p[x];
  }
}

// The row pass of one float row: the interior through weightedRows, the r columns at each end reflected,
// in the same order of sums.
void smoothOneRow(const float* p, int W, const float* k, int r, bool symmetric, float* o) {
  if (W > 2 * r) weightedRows([p](int i) { return p + i; }, k, r, symmetric, W - 2 * r, o + r);
  auto at = [&](int x) { return p[reflectIndex(x, W)]; };
  auto edge = [&](int x) {
    if (symmetric) {
      float a = k[r] * p[x];
      for (int i = 1; i <= r; ++i) a += k[r - i] * (at(x - i) + at(x + i));
      return a;
    }
    float a = 0;
    for (int i = -r; i <= r; ++i) a += k[i + r] * at(x + i);
    return a;
  };
  for (int x = 0; x < std::min(r, W); ++x) {
    o[x] = edge(x);
    if (W - 1 - x >= r) o[W - 1 - x] = edge(W - 1 - x);
  }
}

// Both smoothing entry points, named in their messages. The row pass goes into a ring of `taps` rows (image
// row i in slot i % taps), each image row passed once, just before the first output row that needs it: the
// column pass then reads rows that are still in cache instead of a whole intermediate image from memory
// (the servo's level-1 smoothing wrote and read 0.8 MB a frame for it). Output row y needs rows y - r .. y +
// r reflected, which all lie within [max(0, y - r), min(H - 1, y + r)]: the ring's last `taps` rows. One
// more row holds an 8-bit row widened to float (exact) for its row pass. A symmetric kernel is summed in
// pairs (symmetricRowsAvx2).
void smoothWithKernel(const char* who, const cv::Mat& image, const float* kernel, int taps, cv::Mat* tmp,
                      cv::Mat* out) {
  if (!tmp || !out || image.empty() || (image.type() != CV_32FC1 && image.type() != CV_8UC1))
    throw Error(std::string(who) + ": expected a CV_32FC1 or CV_8UC1 image and two buffers");
  if (!kernel || taps < 1 || taps % 2 == 0)
    throw Error(std::string(who) + ": expected an odd number of taps");
  if (out->data == image.data || tmp->data == image.data) throw Error(std::string(who) + ": not in place");
  if (tmp == out) throw Error(std::string(who) + ": the intermediate and the output must be two buffers");
  const int W = image.cols, H = image.rows, r = taps / 2;
  bool symmetric = true;
  for (int i = 0; i < r; ++i) symmetric = symmetric && kernel[i] == kernel[taps - 1 - i];
  // A ring at least as tall as the kernel is kept: a caller whose kernel varies (the template tracker's
  // blur) does not reallocate it each time the kernel shrinks.
  if (tmp->type() != CV_32FC1 || tmp->cols != W || tmp->rows < taps + 1) tmp->create(taps + 1, W, CV_32F);
  out->create(H, W, CV_32F);
  auto slot = [&](int row) { return tmp->ptr<float>(row % taps); };
  float* widened = tmp->ptr<float>(tmp->rows - 1);
  int passed = 0;  // image rows through the row pass
  for (int y = 0; y < H; ++y) {
    for (; passed <= std::min(H - 1, y + r); ++passed) {
      const float* row = nullptr;
      if (image.depth() == CV_8U) {
        const unsigned char* b = image.ptr<unsigned char>(passed);
        for (int x = 0; x < W; ++x) widened[x] = b[x];
        row = widened;
      } else {
        row = image.ptr<float>(passed);
      }
      smoothOneRow(row, W, kernel, r, symmetric, slot(passed));
    }
    weightedRows([&](int i) { return slot(reflectIndex(y + i - r, H)); }, kernel, r, symmetric, W,
                 out->ptr<float>(y));
  }
}

}  // namespace

void gaussianSmooth(const cv::Mat& image, double sigma, cv::Mat* tmp, cv::Mat* out) {
  if (!(sigma > 0)) throw Error("gaussianSmooth: sigma must be positive");
  const int r = static_cast<int>(std::ceil(3 * sigma));
  float k[64];
  if (2 * r + 1 > 64) throw Error("gaussianSmooth: sigma too large");
  double sum = 0;
  for (int i = -r; i <= r; ++i)
    sum += k[i + r] = static_cast<float>(std::exp(-0.5 * i * i / (sigma * sigma)));
  for (int i = 0; i <= 2 * r; ++i) k[i] = static_cast<float>(k[i] / sum);
  smoothWithKernel("gaussianSmooth", image, k, 2 * r + 1, tmp, out);
}

void separableSmooth(const cv::Mat& image, const float* kernel, int taps, cv::Mat* tmp, cv::Mat* out) {
  smoothWithKernel("separableSmooth", image, kernel, taps, tmp, out);
}

WobbleMeter::WobbleMeter(int level, int far_level, double far_smoothing)
    : level_(level), far_level_(far_level), far_smoothing_(far_smoothing) {
  if (level < 0 || far_level < level || far_level > 6)
    throw Error("WobbleMeter: need 0 <= level <= far_level <= 6");
  if (!(far_smoothing > 0)) throw Error("WobbleMeter: far_smoothing must be positive");
}

WobbleSample WobbleMeter::measure(const cv::Mat& frame) {
  WobbleSample s;
  // At level 0 the frame is measured as it is: its float copy would hold the same values. An 8-bit frame
  // is binned to the far level in one pass: the block means of block means are the block means, exactly
  // (power-of-two scales of integer sums), so only a float frame goes through the fine level.
  if (level_ > 0) binImage(frame, level_, &fine_);
  const cv::Mat& fine = level_ > 0 ? fine_ : frame;
  s.G = measureDefocus(fine, cv::Rect(), 3, false).gradient_energy;
  if (frame.depth() == CV_8U)
    binImage(frame, far_level_, &far_);
  else
    binImage(fine, far_level_ - level_, &far_);
  gaussianSmooth(far_, far_smoothing_, &tmp_, &far_smooth_);
  const int border = 3 + static_cast<int>(std::ceil(3 * far_smoothing_));
  const DefocusMeasures m = measureDefocus(far_smooth_, cv::Rect(), border, true);
  s.G_far = m.gradient_energy;
  s.dG_dvariance_far = m.dG_dvariance;
  return s;
}

}  // namespace semvs
