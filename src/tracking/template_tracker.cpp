#include "semvs/tracking/template_tracker.hpp"

#include "semvs/core/status.hpp"
#include "semvs/features/defocus.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <opencv2/core.hpp>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <sstream>

namespace semvs {

namespace {

constexpr int kNumParams = 5;  // theta, tx, ty, log scale, variance
using Mat5 = Eigen::Matrix<double, kNumParams, kNumParams>;
using Vec5 = Eigen::Matrix<double, kNumParams, 1>;
constexpr double kSmallVariance = 0.5;  // px^2: below, the 3-tap kernel of exact variance
constexpr int kMaxMadSamples = 4096;
constexpr double kMadToStd = 1.4826;

// Built for AVX2 as well as the baseline, the loader picking the clone the CPU runs (GCC function
// multi-versioning): the per-point loops (the sampling, the normal equations, the linearisation and its
// blur) are the tracker's time.
// Not under ThreadSanitizer: the ifunc resolver would run, instrumented, before the sanitizer is set up.
#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__) && !defined(__SANITIZE_THREAD__)
#define SEMVS_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define SEMVS_CLONES
#endif

int reflect(int i, int n) {
  while (i < 0 || i >= n) i = i < 0 ? -i - 1 : 2 * n - i - 1;
  return i;
}

// [v/2, 1 - v, v/2] along rows then columns: variance v exactly, the heat equation's first step.
SEMVS_CLONES void blur3(const cv::Mat& in, double v, cv::Mat* tmp, cv::Mat* out) {
  const float side = static_cast<float>(v / 2), centre = static_cast<float>(1 - v);
  const int W = in.cols, H = in.rows;
  tmp->create(H, W, CV_32F);
  out->create(H, W, CV_32F);
  for (int y = 0; y < H; ++y) {
    const float* p = in.ptr<float>(y);
    float* o = tmp->ptr<float>(y);
    // The interior without the reflection, so that the loop vectorizes.
    for (int x : {0, W - 1}) o[x] = centre * p[x] + side * (p[reflect(x - 1, W)] + p[reflect(x + 1, W)]);
    for (int x = 1; x < W - 1; ++x) o[x] = centre * p[x] + side * (p[x - 1] + p[x + 1]);
  }
  for (int y = 0; y < H; ++y) {
    const float* a = tmp->ptr<float>(reflect(y - 1, H));
    const float* b = tmp->ptr<float>(y);
    const float* c = tmp->ptr<float>(reflect(y + 1, H));
    float* o = out->ptr<float>(y);
    for (int x = 0; x < W; ++x) o[x] = centre * b[x] + side * (a[x] + c[x]);
  }
}

// Std factor of white noise through the 2D blur of variance v: the sum of the squared 1D taps.
double noiseGain(double v) {
  if (v <= 0) return 1;
  if (v < kSmallVariance) return 2 * (v / 2) * (v / 2) + (1 - v) * (1 - v);
  const double s = std::sqrt(v);
  const int r = static_cast<int>(std::ceil(3 * s));
  double sum = 0, sum2 = 0;
  for (int i = -r; i <= r; ++i) {
    const double k = std::exp(-0.5 * i * i / v);
    sum += k;
    sum2 += k * k;
  }
  return sum2 / (sum * sum);
}

// The 1D taps of blurVariance's kernel of variance v (one tap of 1 for v <= 0).
int blurTaps(double v, double* k, int max_taps) {
  if (v <= 0) {
    k[0] = 1;
    return 0;
  }
  if (v < kSmallVariance) {
    k[0] = k[2] = v / 2;
    k[1] = 1 - v;
    return 1;
  }
  const int r = std::min(static_cast<int>(std::ceil(3 * std::sqrt(v))), (max_taps - 1) / 2);
  double sum = 0;
  for (int i = -r; i <= r; ++i) sum += k[i + r] = std::exp(-0.5 * i * i / v);
  for (int i = 0; i <= 2 * r; ++i) k[i] /= sum;
  return r;
}

// For the 2D kernel g of variance v and its 5-point Laplacian: A = sum g lap(g), B = sum lap(g)^2. The
// template's noise variance through g + c lap(g) is sigma^2 (sum g^2 + 2 c A + c^2 B).
void kernelMoments(double v, double* A, double* B) {
  double k[96] = {0};
  const int r = blurTaps(v, k, 95);
  const int n = 2 * r + 3;  // one ring of zeros for the Laplacian
  auto g = [&](int y, int x) {
    return (y < 1 || x < 1 || y > n - 2 || x > n - 2) ? 0.0 : k[y - 1] * k[x - 1];
  };
  double a = 0, b = 0;
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x) {
      const double lap = g(y, x - 1) + g(y, x + 1) + g(y - 1, x) + g(y + 1, x) - 4 * g(y, x);
      a += g(y, x) * lap;
      b += lap * lap;
    }
  *A = a;
  *B = b;
}

// Bilinear sample of a CV_32F image at (x, y) in its own pixel coordinates; false outside.
inline bool sample(const float* data, size_t stride, int cols, int rows, double x, double y, float* value) {
  if (!(x >= 0 && y >= 0 && x < cols - 1 && y < rows - 1)) return false;
  const int ix = static_cast<int>(x), iy = static_cast<int>(y);
  const float fx = static_cast<float>(x - ix), fy = static_cast<float>(y - iy);
  const float* p = data + iy * stride + ix;
  const float* q = p + stride;
  const float top = p[0] + fx * (p[1] - p[0]);
  const float bottom = q[0] + fx * (q[1] - q[0]);
  *value = top + fy * (bottom - top);
  return true;
}

inline bool sample(const cv::Mat& m, double x, double y, float* value) {
  return sample(m.ptr<float>(0), m.step1(), m.cols, m.rows, x, y, value);
}

// Immerkaer's noise estimate ("Fast noise variance estimation") over `r` of a CV_32F image, every
// `stride`-th row and column: the Laplacian-difference mask cancels smooth structure.
double noiseStd(const cv::Mat& m, cv::Rect r, int stride) {
  r &= cv::Rect(1, 1, m.cols - 2, m.rows - 2);
  if (r.width <= 0 || r.height <= 0) return 0;
  double sum = 0;
  long n = 0;
  for (int y = r.y; y < r.y + r.height; y += stride) {
    const float* a = m.ptr<float>(y - 1);
    const float* b = m.ptr<float>(y);
    const float* c = m.ptr<float>(y + 1);
    for (int x = r.x; x < r.x + r.width; x += stride) {
      const float v = a[x - 1] - 2 * a[x] + a[x + 1] - 2 * (b[x - 1] - 2 * b[x] + b[x + 1]) + c[x - 1] -
                      2 * c[x] + c[x + 1];
      sum += v * v;
      ++n;
    }
  }
  // The mask's squared taps sum to 36: the variance form, which does not assume Gaussian noise (the
  // SEM's is clipped at 0 and 255 and grows with the signal).
  return n ? std::sqrt(sum / (36.0 * n)) : 0;
}

// The order-preserving integer image of a float: negative values' bits flipped, positive ones' sign set.
inline std::uint32_t orderKey(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return u >> 31 ? ~u : u | 0x80000000u;
}

// The k-th smallest of the n values whose keys are in key[] (0-based: nth_element's value at k): a radix
// select on the order-preserving images, three counting passes of 11, 11 and 10 bits, each keeping the
// keys of the bin that holds the k-th (from key[] into spare[] and back: compacting in place would make
// each load wait on the store before it). As exact as sorting, without the comparisons' unpredictable
// branches (the robust scale is taken at every Gauss-Newton step). Two histograms, for the even and the
// odd keys: residuals fall in few bins, and one would chain every count on the last.
float kthSmallest(std::uint32_t* key, std::uint32_t* spare, int n, int k) {
  for (int shift : {21, 10, 0}) {
    const std::uint32_t mask = shift ? 2047u : 1023u;
    std::uint32_t count[2][2048];
    std::memset(count, 0, sizeof count);
    std::uint32_t lowest = mask;  // the scan for the k-th starts at the lowest bin filled
    int i = 0;
    for (; i + 2 <= n; i += 2) {
      const std::uint32_t a = (key[i] >> shift) & mask, b = (key[i + 1] >> shift) & mask;
      ++count[0][a];
      ++count[1][b];
      lowest = std::min(lowest, std::min(a, b));
    }
    if (i < n) {
      const std::uint32_t a = (key[i] >> shift) & mask;
      ++count[0][a];
      lowest = std::min(lowest, a);
    }
    std::uint32_t bin = lowest, below = 0;
    while (below + count[0][bin] + count[1][bin] <= static_cast<std::uint32_t>(k))
      below += count[0][bin] + count[1][bin], ++bin;
    k -= static_cast<int>(below);
    if (shift == 0) {
      // All the keys of that bin are equal: the k-th.
      const std::uint32_t u = (key[0] & ~mask) | bin;
      const std::uint32_t bits = u >> 31 ? u & 0x7fffffffu : ~u;
      float value;
      std::memcpy(&value, &bits, sizeof value);
      return value;
    }
    int kept = 0;
    for (i = 0; i < n; ++i) {
      spare[kept] = key[i];
      kept += ((key[i] >> shift) & mask) == bin;
    }
    n = kept;
    std::swap(key, spare);
  }
  return 0;  // not reached
}

// Robust std of the values where m is 1: 1.4826 median |e - median e|, on a strided subset (the buffers
// are reused).
double madStd(const float* e, const float* m, int n, std::vector<float>* buf,
              std::vector<std::uint32_t>* keys) {
  const int stride = std::max(1, n / kMaxMadSamples);
  buf->resize((n + stride - 1) / stride);
  keys->resize(2 * buf->size());
  float* v = buf->data();
  std::uint32_t* key = keys->data();
  int count = 0;
  for (int i = 0; i < n; i += stride) {
    v[count] = e[i];
    key[count] = orderKey(e[i]);
    count += m[i] != 0;
  }
  if (count == 0) return 0;
  const int mid = count / 2;
  std::uint32_t* spare = key + buf->size();
  const float median = kthSmallest(key, spare, count, mid);
  for (int i = 0; i < count; ++i) key[i] = orderKey(std::fabs(v[i] - median));
  return kMadToStd * kthSmallest(key, spare, count, mid);
}

// The point arrays are padded to a multiple of this with points of zero mask, so that the accumulation
// runs whole groups of lanes without a tail.
constexpr int kLanes = 8;
constexpr int kSums = 22;  // the upper triangle of H (15), g (5), sum w and sum w e^2

constexpr float kFar = 1 << 30;  // px: beyond any frame

// The warp's offset split into whole pixels and a fraction: the coordinates are computed in float from
// the fraction, where they stay within the template's reach (182 px for a 256 px template, resolved to
// 1.5e-5 px), the whole pixels added as integers. Eight floats a vector instead of four doubles.
struct SampleFrame {
  const float* data;
  long stride;
  int ox, oy, max_x, max_y;  // whole-pixel offset; the largest top-left pixel of a bilinear cell
  float fx, fy, c, s;        // fractional offset, the scaled rotation
};

// The residuals e = I(w(x)) - T - dv/2 L of points [i0, n) and their mask m (1 where w(x) is inside the
// frame, else e = m = 0); returns the number inside. Bilinear sampling as `sample`, without a branch on
// the inside test (the outside points read pixel 0).
long sampleResidualsScalar(const SampleFrame& f, const float* xs, const float* ys, const float* T,
                           const float* L, float half_dv, int i0, int n, float* e, float* m) {
  long inside = 0;
  for (int i = i0; i < n; ++i) {
    const float x = xs[i], y = ys[i];
    const float u = f.fx + f.c * x - f.s * y, v = f.fy + f.s * x + f.c * y;
    // Clamped before the conversion, which a diverged warp (huge or NaN) would overflow (outside anyway);
    // floor by the conversion, which the baseline instruction set has (std::floor is a call there).
    const float mu = u > -kFar ? u : -kFar, mv = v > -kFar ? v : -kFar;  // NaN: -kFar
    const float cu = mu < kFar ? mu : kFar, cv = mv < kFar ? mv : kFar;
    const float tu = static_cast<float>(static_cast<int>(cu)), tv = static_cast<float>(static_cast<int>(cv));
    const float fu = tu > cu ? tu - 1 : tu, fv = tv > cv ? tv - 1 : tv;
    const int ix = f.ox + static_cast<int>(fu), iy = f.oy + static_cast<int>(fv);
    const bool ok = ix >= 0 && iy >= 0 && ix <= f.max_x && iy <= f.max_y;
    const float* p = f.data + (ok ? iy * f.stride + ix : 0);
    const float* q = p + f.stride;
    const float ax = u - fu, ay = v - fv;
    const float top = p[0] + ax * (p[1] - p[0]);
    const float bottom = q[0] + ax * (q[1] - q[0]);
    const float value = top + ay * (bottom - top);
    e[i] = ok ? value - T[i] - half_dv * L[i] : 0.0f;
    m[i] = ok ? 1.0f : 0.0f;
    inside += ok;
  }
  return inside;
}

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
// The scalar loop's arithmetic eight points at a time (the same values bit for bit). The loop is the
// tracker's time with the accumulation below: every point of every Gauss-Newton step.
__attribute__((target("avx2"))) long sampleResidualsAvx2(const SampleFrame& f, const float* xs,
                                                         const float* ys, const float* T, const float* L,
                                                         float half_dv, int n, float* e, float* m) {
  const __m256 vfx = _mm256_set1_ps(f.fx), vfy = _mm256_set1_ps(f.fy);
  const __m256 vc = _mm256_set1_ps(f.c), vs = _mm256_set1_ps(f.s);
  const __m256i vox = _mm256_set1_epi32(f.ox), voy = _mm256_set1_epi32(f.oy);
  const __m256i minus1 = _mm256_set1_epi32(-1), vmx = _mm256_set1_epi32(f.max_x + 1);
  const __m256i vmy = _mm256_set1_epi32(f.max_y + 1), vstride = _mm256_set1_epi32(static_cast<int>(f.stride));
  const __m256 hdv = _mm256_set1_ps(half_dv), one = _mm256_set1_ps(1.0f);
  const __m256i iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  const __m256 far = _mm256_set1_ps(kFar), minus_far = _mm256_set1_ps(-kFar);
  const float* data = f.data;
  const float* q = data + f.stride;
  long inside = 0;
  int i = 0;
  for (; i + 8 <= n; i += 8) {
    const __m256 x = _mm256_loadu_ps(xs + i), y = _mm256_loadu_ps(ys + i);
    const __m256 u = _mm256_sub_ps(_mm256_add_ps(vfx, _mm256_mul_ps(vc, x)), _mm256_mul_ps(vs, y));
    const __m256 v = _mm256_add_ps(_mm256_add_ps(vfy, _mm256_mul_ps(vs, x)), _mm256_mul_ps(vc, y));
    // max(NaN, -far) is -far, as in the scalar loop.
    const __m256 fu = _mm256_floor_ps(_mm256_min_ps(_mm256_max_ps(u, minus_far), far));
    const __m256 fv = _mm256_floor_ps(_mm256_min_ps(_mm256_max_ps(v, minus_far), far));
    const __m256i ix = _mm256_add_epi32(vox, _mm256_cvttps_epi32(fu));
    const __m256i iy = _mm256_add_epi32(voy, _mm256_cvttps_epi32(fv));
    const __m256i ok =
        _mm256_and_si256(_mm256_and_si256(_mm256_cmpgt_epi32(ix, minus1), _mm256_cmpgt_epi32(iy, minus1)),
                         _mm256_and_si256(_mm256_cmpgt_epi32(vmx, ix), _mm256_cmpgt_epi32(vmy, iy)));
    const __m256 ax = _mm256_sub_ps(u, fu), ay = _mm256_sub_ps(v, fv);
    const __m256i at = _mm256_and_si256(ok, _mm256_add_epi32(_mm256_mullo_epi32(iy, vstride), ix));
    __m256 p0, p1, q0, q1;
    const int first = _mm256_cvtsi256_si32(at);
    if (_mm256_movemask_epi8(_mm256_cmpeq_epi32(at, _mm256_add_epi32(_mm256_set1_epi32(first), iota))) ==
        -1) {
      // The eight cells side by side in one row (at small rotations, most groups of eight): four loads.
      p0 = _mm256_loadu_ps(data + first), p1 = _mm256_loadu_ps(data + first + 1);
      q0 = _mm256_loadu_ps(q + first), q1 = _mm256_loadu_ps(q + first + 1);
    } else {
      // Each point's four neighbours by two 8-byte loads (the pixel and its right neighbour, in its row
      // and the next), transposed into the four vectors: on the machine measured (AMD EPYC) a little
      // faster than the gather instructions, with 8-byte elements (half the elements of 4-byte ones).
      alignas(32) int idx[8];
      _mm256_store_si256(reinterpret_cast<__m256i*>(idx), at);
      __m128 nb[8];
      for (int k = 0; k < 8; ++k) {
        // Through memcpy: a float pair is only 4-byte aligned, and _mm_load_sd dereferences a double*
        // (UBSan's "misaligned load"); the copies compile to the same two 8-byte loads.
        double pair_p = 0, pair_q = 0;
        std::memcpy(&pair_p, data + idx[k], sizeof pair_p);
        std::memcpy(&pair_q, q + idx[k], sizeof pair_q);
        nb[k] = _mm_castpd_ps(_mm_set_pd(pair_q, pair_p));
      }
      _MM_TRANSPOSE4_PS(nb[0], nb[1], nb[2], nb[3]);
      _MM_TRANSPOSE4_PS(nb[4], nb[5], nb[6], nb[7]);
      p0 = _mm256_setr_m128(nb[0], nb[4]), p1 = _mm256_setr_m128(nb[1], nb[5]);
      q0 = _mm256_setr_m128(nb[2], nb[6]), q1 = _mm256_setr_m128(nb[3], nb[7]);
    }
    const __m256 top = _mm256_add_ps(p0, _mm256_mul_ps(ax, _mm256_sub_ps(p1, p0)));
    const __m256 bottom = _mm256_add_ps(q0, _mm256_mul_ps(ax, _mm256_sub_ps(q1, q0)));
    const __m256 value = _mm256_add_ps(top, _mm256_mul_ps(ay, _mm256_sub_ps(bottom, top)));
    const __m256 r = _mm256_sub_ps(_mm256_sub_ps(value, _mm256_loadu_ps(T + i)),
                                   _mm256_mul_ps(hdv, _mm256_loadu_ps(L + i)));
    const __m256 bits = _mm256_castsi256_ps(ok);
    _mm256_storeu_ps(e + i, _mm256_and_ps(r, bits));
    _mm256_storeu_ps(m + i, _mm256_and_ps(one, bits));
    inside += __builtin_popcount(_mm256_movemask_ps(bits));
  }
  return inside + sampleResidualsScalar(f, xs, ys, T, L, half_dv, i, n, e, m);
}

bool hasAvx2() {
  static const bool yes = (__builtin_cpu_init(), __builtin_cpu_supports("avx2"));
  return yes;
}
#endif

long sampleResiduals(const SampleFrame& f, const float* xs, const float* ys, const float* T, const float* L,
                     float half_dv, int n, float* e, float* m) {
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
  if (hasAvx2()) return sampleResidualsAvx2(f, xs, ys, T, L, half_dv, n, e, m);
#endif
  return sampleResidualsScalar(f, xs, ys, T, L, half_dv, 0, n, e, m);
}

// Eight floats a vector (GCC's vector extension): AVX registers in the AVX2 clone, pairs of SSE ones in the
// baseline. Only inside the functions below, none passed or returned (that would change the ABI).
typedef float Lanes __attribute__((vector_size(kLanes * sizeof(float))));

// The weighted normal equations' sums over the points (sd: kNumParams arrays of `ns` floats). Each lane
// sums a block of points in float (the products are of floats) and each block's sums go to double, so
// that the rounding does not grow with the template's size.
// Without the scale (its rows are not used), its six sums are left at 0 and its array is not read.
template <TrackerLoss kLoss, bool kScale>
inline __attribute__((always_inline)) void accumulateWith(const float* e, const float* m, const float* sd,
                                                          int ns, int n, float inv_scale, float k,
                                                          double* sums) {
  constexpr int kBlock = 64 * kLanes;
  const float *s0 = sd, *s1 = sd + ns, *s2 = sd + 2 * ns, *s3 = sd + 3 * ns, *s4 = sd + 4 * ns;
  for (int b = 0; b < n; b += kBlock) {
    const int end = std::min(n, b + kBlock);
    Lanes a[kSums] = {};
    for (int i = b; i < end; i += kLanes) {
      Lanes ej, mj, d0, d1, d2, d3, d4;
      std::memcpy(&ej, e + i, sizeof ej);
      std::memcpy(&mj, m + i, sizeof mj);
      std::memcpy(&d0, s0 + i, sizeof d0);
      std::memcpy(&d1, s1 + i, sizeof d1);
      std::memcpy(&d2, s2 + i, sizeof d2);
      if constexpr (kScale)
        std::memcpy(&d3, s3 + i, sizeof d3);
      else
        d3 = Lanes{};
      std::memcpy(&d4, s4 + i, sizeof d4);
      // The robust weight at |e| / scale, without a branch.
      const Lanes one = Lanes{} + 1.0f, kv = Lanes{} + k, r = (ej < 0 ? -ej : ej) * inv_scale;
      Lanes w = mj;
      if constexpr (kLoss == TrackerLoss::kHuber) {
        w *= r <= kv ? one : kv / r;
      } else if constexpr (kLoss == TrackerLoss::kTukey) {
        const Lanes t = r / kv, q = one - t * t;
        w *= r < kv ? q * q : Lanes{};
      } else {
        (void)r;
      }
      const Lanes w0 = w * d0, w1 = w * d1, w2 = w * d2, w3 = w * d3, w4 = w * d4, we = w * ej;
      a[0] += w0 * d0, a[1] += w0 * d1, a[2] += w0 * d2, a[4] += w0 * d4;
      a[5] += w1 * d1, a[6] += w1 * d2, a[8] += w1 * d4;
      a[9] += w2 * d2, a[11] += w2 * d4;
      a[14] += w4 * d4;
      a[15] += d0 * we, a[16] += d1 * we, a[17] += d2 * we, a[19] += d4 * we;
      if constexpr (kScale) {
        a[3] += w0 * d3, a[7] += w1 * d3, a[10] += w2 * d3, a[12] += w3 * d3, a[13] += w3 * d4;
        a[18] += d3 * we;
      }
      a[20] += w, a[21] += we * ej;
    }
    for (int r = 0; r < kSums; ++r)
      for (int l = 0; l < kLanes; ++l) sums[r] += a[r][l];
  }
}

// The template's values, Laplacians and steepest-descent images along a run of n pixels from p.
SEMVS_CLONES void lineariseRun(const float* __restrict p, long stride, const float* __restrict xs,
                               const float* __restrict ys, int n, float* __restrict T, float* __restrict L,
                               float* __restrict s0, float* __restrict s1, float* __restrict s2,
                               float* __restrict s3, float* __restrict s4) {
  const float* __restrict up = p - stride, * __restrict down = p + stride;
  for (int i = 0; i < n; ++i) {
    const float gx = 0.5f * (p[i + 1] - p[i - 1]), gy = 0.5f * (down[i] - up[i]);
    const float x = xs[i], y = ys[i];
    const float lap = p[i + 1] + p[i - 1] + down[i] + up[i] - 4 * p[i];
    T[i] = p[i];
    L[i] = lap;
    s0[i] = gy * x - gx * y;  // d w / d theta at identity: (-y, x)
    s1[i] = gx;
    s2[i] = gy;
    s3[i] = gx * x + gy * y;  // d w / d log s: (x, y)
    s4[i] = 0.5f * lap;       // d B_v T / d v = 1/2 lap
  }
}

// n: a multiple of kLanes.
template <bool kScale>
inline __attribute__((always_inline)) void accumulateFor(TrackerLoss loss, const float* e, const float* m,
                                                         const float* sd, int ns, int n, float inv_scale,
                                                         float k, double* sums) {
  switch (loss) {
    case TrackerLoss::kHuber:
      accumulateWith<TrackerLoss::kHuber, kScale>(e, m, sd, ns, n, inv_scale, k, sums);
      return;
    case TrackerLoss::kTukey:
      accumulateWith<TrackerLoss::kTukey, kScale>(e, m, sd, ns, n, inv_scale, k, sums);
      return;
    case TrackerLoss::kNone:
      break;
  }
  accumulateWith<TrackerLoss::kNone, kScale>(e, m, sd, ns, n, inv_scale, k, sums);
}

SEMVS_CLONES void accumulateNormal(TrackerLoss loss, bool scale, const float* e, const float* m,
                                   const float* sd, int ns, int n, float inv_scale, float k, double* sums) {
  std::fill(sums, sums + kSums, 0.0);
  if (scale)
    accumulateFor<true>(loss, e, m, sd, ns, n, inv_scale, k, sums);
  else
    accumulateFor<false>(loss, e, m, sd, ns, n, inv_scale, k, sums);
}

cv::Mat asFloat(const cv::Mat& image) {
  cv::Mat f;
  image.convertTo(f, CV_32F);
  return f;
}

void checkImage(const cv::Mat& image, const char* what) {
  if (image.empty() || image.channels() != 1 || (image.depth() != CV_8U && image.depth() != CV_32F))
    throw Error(std::string(what) + ": expected a CV_8U or CV_32F single-channel image");
}

cv::Mat wrap(const vpImage<unsigned char>& image) {
  return cv::Mat(static_cast<int>(image.getHeight()), static_cast<int>(image.getWidth()), CV_8UC1,
                 const_cast<unsigned char*>(image.bitmap));
}

int floorTo(int x, int k) {
  return (x >= 0 ? x / k : -((-x + k - 1) / k)) * k;
}
int ceilTo(int x, int k) {
  return floorTo(x + k - 1, k);
}

}  // namespace

void blurVariance(const cv::Mat& image, double variance, cv::Mat* tmp, cv::Mat* out) {
  if (!tmp || !out || image.empty() || image.type() != CV_32FC1)
    throw Error("blurVariance: expected a CV_32FC1 image and two buffers");
  if (variance <= 0)
    image.copyTo(*out);
  else if (variance < kSmallVariance)
    blur3(image, variance, tmp, out);
  else
    gaussianSmooth(image, std::sqrt(variance), tmp, out);
}

void TemplateTrackerOptions::validate() const {
  auto bad = [](const std::string& field, const std::string& expected) {
    throw Error("TemplateTrackerOptions." + field + ": " + expected);
  };
  if (pyramid_levels < 1 || pyramid_levels > 6) bad("pyramid_levels", "must be in [1, 6]");
  if (max_iterations < 1 || max_iterations > 1000) bad("max_iterations", "must be in [1, 1000]");
  if (!(convergence_px > 0 && convergence_px < 1)) bad("convergence_px", "must be in (0, 1)");
  if (!(max_blur_sigma > 0 && max_blur_sigma <= 10)) bad("max_blur_sigma", "must be in (0, 10] px");
  if (!(relinearize_variance > 0 && relinearize_variance <= 4))
    bad("relinearize_variance", "must be in (0, 4] px^2");
  if (!(huber_k > 0 && std::isfinite(huber_k))) bad("huber_k", "must be positive");
  if (!(tukey_c > 0 && std::isfinite(tukey_c))) bad("tukey_c", "must be positive");
  if (!(search_margin_px >= 0 && search_margin_px <= 1000)) bad("search_margin_px", "must be in [0, 1000]");
  if (!(max_residual_ratio > 1 && std::isfinite(max_residual_ratio)))
    bad("max_residual_ratio", "must be above 1");
  if (!(max_residual_contrast >= 0 && max_residual_contrast <= 2))
    bad("max_residual_contrast", "must be in [0, 2]");
  if (!(min_visible_fraction > 0 && min_visible_fraction <= 1))
    bad("min_visible_fraction", "must be in (0, 1]");
  if (!(min_information >= 0 && min_information < 1)) bad("min_information", "must be in [0, 1)");
  if (blur_level < 0 || blur_level > 5) bad("blur_level", "must be in [0, 5]");
}

const char* toString(TrackStatus status) {
  switch (status) {
    case TrackStatus::kTracked:
      return "tracked";
    case TrackStatus::kNotConverged:
      return "not converged";
    case TrackStatus::kLost:
      return "lost (residual above the noise)";
    case TrackStatus::kDegenerate:
      return "degenerate (no texture along some parameter)";
    case TrackStatus::kLeftImage:
      return "template left the image";
  }
  return "?";
}

Eigen::Vector2d TemplateWarp::map(const Eigen::Vector2d& c0, const Eigen::Vector2d& x) const {
  const double c = std::cos(theta), s = std::sin(theta);
  return {c0.x() + tx + scale * (c * x.x() - s * x.y()), c0.y() + ty + scale * (s * x.x() + c * x.y())};
}

std::string TrackResult::summary() const {
  std::ostringstream out;
  out << toString(status) << ": theta " << warp.theta * 180 / M_PI << " deg, t (" << warp.tx << ", "
      << warp.ty << ") px";
  if (warp.scale != 1) out << ", scale " << warp.scale;
  out << ", sigma " << sigma_px << " px, residual " << residual_std << " for noise " << noise_std << ", "
      << iterations << " iterations, confidence " << confidence;
  return out.str();
}

// One pyramid level: the template's points and their linearisation, and the frame's region.
struct TrackerLevel {
  int index = 0;
  double step = 1;  // 2^index full-resolution pixels per level pixel
  // Template (first frame).
  cv::Mat raw;                // CV_32F region of the first frame around the template
  cv::Point raw_origin;       // its top-left, level pixels
  Eigen::Vector2d c0;         // template centre, level pixels
  std::vector<float> xs, ys;  // points relative to c0
  // The points as runs of consecutive pixels of a row of raw (the template's rows, all of them unless
  // the region is clipped): the linearisation reads them as contiguous memory.
  struct Run {
    int first, row, col, length;  // first point, its pixel in raw
  };
  std::vector<Run> runs;
  cv::Rect span;                    // the pixels of raw the points and their 4 neighbours cover
  double radius = 0;                // largest |x|
  double lin_b = -1;                // template blur (level px^2) of the linearisation; -1: none yet
  double noise_A = 0, noise_B = 0;  // kernelMoments(lin_b): the template noise the blur term removes
  cv::Mat blurred, tmp;
  std::vector<float> T, L;  // template value, Laplacian
  int padded = 0;           // the point count rounded up to kLanes
  std::vector<float> sd;    // steepest-descent images, kNumParams arrays of `padded` (0 on the padding)
  // Frame.
  cv::Mat frame, frame_blurred, frame_tmp;
  cv::Point frame_origin;
  double frame_a = -1;       // frame blur (level px^2) of frame_blurred; -1: not blurred for this frame
  std::vector<float> e, in;  // residuals and the inside mask (1 or 0), `padded` long (0 on the padding)
};

struct TemplateTracker::Impl {
  TemplateTrackerOptions options;
  bool initialized = false;
  cv::Rect rect;
  Eigen::Vector2d c0 = Eigen::Vector2d::Zero();
  cv::Size image_size;
  int image_type = -1;
  int levels = 1;
  int align = 1;  // 2^(levels - 1): frame regions start on multiples of this
  std::vector<TrackerLevel> pyramid;
  cv::Size roi_size;
  double template_noise = 0;
  double template_contrast = 0;  // std of the template's grey levels
  cv::Mat frame_float;           // CV_8U frames are converted in their region only
  std::vector<float> mad_buf;
  std::vector<std::uint32_t> mad_keys;
  // State, full-resolution units: current estimate and the previous frame's (for the prediction).
  Vec5 state = Vec5::Zero(), previous = Vec5::Zero();  // theta, tx, ty, log scale, v
  bool has_previous = false;

  void setupLevels(const cv::Mat& image);
  int blurLevel() const { return std::min(options.blur_level, levels - 1); }
  void linearise(TrackerLevel& lv, double b);
  void prepareFrame(const cv::Mat& image, const Vec5& predicted);
  const cv::Mat& frameFor(TrackerLevel& lv, double a);
  double threshold(double v_level, double step) const {
    return std::max(options.relinearize_variance / (step * step), 0.25 * std::fabs(v_level));
  }
  int runLevel(TrackerLevel& lv, Vec5* p, bool fine, TrackResult* result, Mat5* hessian, double* sigma2);
};

void TemplateTracker::Impl::setupLevels(const cv::Mat& image) {
  const int min_side = std::min(rect.width, rect.height);
  levels = 1;
  while (levels < options.pyramid_levels && (min_side >> levels) >= 16) ++levels;
  align = 1 << (levels - 1);
  const int blur_margin = static_cast<int>(std::ceil(3 * options.max_blur_sigma)) + 2;
  const int W = floorTo(image.cols, align), H = floorTo(image.rows, align);
  const int m = blur_margin + align;
  const int x0 = std::max(0, floorTo(rect.x - m, align)), y0 = std::max(0, floorTo(rect.y - m, align));
  const int x1 = std::min(W, ceilTo(rect.x + rect.width + m, align));
  const int y1 = std::min(H, ceilTo(rect.y + rect.height + m, align));
  const cv::Rect region(x0, y0, x1 - x0, y1 - y0);
  pyramid.assign(levels, TrackerLevel());
  image(region).convertTo(pyramid[0].raw, CV_32F);
  for (int l = 0; l < levels; ++l) {
    TrackerLevel& lv = pyramid[l];
    lv.index = l;
    lv.step = 1 << l;
    if (l > 0) binImage(pyramid[l - 1].raw, 1, &lv.raw);
    lv.raw_origin = cv::Point(x0 >> l, y0 >> l);
    lv.c0 = (c0 + Eigen::Vector2d::Constant(0.5)) / lv.step - Eigen::Vector2d::Constant(0.5);
    const int j0 = ceilTo(rect.x, 1 << l) >> l, j1 = floorTo(rect.x + rect.width, 1 << l) >> l;
    const int i0 = ceilTo(rect.y, 1 << l) >> l, i1 = floorTo(rect.y + rect.height, 1 << l) >> l;
    for (int i = i0; i < i1; ++i)
      for (int j = j0; j < j1; ++j) {
        const int col = j - lv.raw_origin.x, row = i - lv.raw_origin.y;
        if (col < 1 || row < 1 || col > lv.raw.cols - 2 || row > lv.raw.rows - 2) continue;
        lv.xs.push_back(static_cast<float>(j - lv.c0.x()));
        lv.ys.push_back(static_cast<float>(i - lv.c0.y()));
        const int k = static_cast<int>(lv.xs.size()) - 1;
        if (!lv.runs.empty() && lv.runs.back().row == row &&
            lv.runs.back().col + lv.runs.back().length == col)
          ++lv.runs.back().length;
        else
          lv.runs.push_back({k, row, col, 1});
        lv.span |= cv::Rect(col - 1, row - 1, 3, 3);
        lv.radius = std::max(lv.radius, std::hypot(double(lv.xs.back()), double(lv.ys.back())));
      }
    const size_t n = lv.xs.size();
    lv.padded = static_cast<int>((n + kLanes - 1) / kLanes * kLanes);
    lv.T.resize(n);
    lv.L.resize(n);
    lv.sd.assign(static_cast<size_t>(lv.padded) * kNumParams, 0.0f);
    lv.e.assign(lv.padded, 0.0f);
    lv.in.assign(lv.padded, 0.0f);
  }
  const cv::Rect inner(rect.x - x0, rect.y - y0, rect.width, rect.height);
  template_noise = noiseStd(pyramid[0].raw, inner, 1);
  cv::Scalar mean, stddev;
  cv::meanStdDev(pyramid[0].raw(inner), mean, stddev);
  template_contrast = stddev[0];
  // The frame region: the template turned any way (scale up to 1.25), the search margin and the blur's.
  const double max_scale = options.estimate_scale ? 1.25 : 1.0;
  const double half = max_scale * 0.5 * std::hypot(rect.width, rect.height) + options.search_margin_px + m;
  const int side = ceilTo(static_cast<int>(std::ceil(2 * half)), align);
  roi_size = cv::Size(std::min(side, W), std::min(side, H));
}

void TemplateTracker::Impl::linearise(TrackerLevel& lv, double b) {
  // Only the pixels the points read are blurred, with the kernel's reach around them: the same values as
  // blurring all of raw (reflection only where that region meets raw's border, as it would there).
  cv::Mat src = lv.raw;
  cv::Point origin(0, 0);
  if (b > 0) {
    const int r = b < kSmallVariance ? 1 : static_cast<int>(std::ceil(3 * std::sqrt(b)));
    const cv::Rect region =
        cv::Rect(lv.span.x - r, lv.span.y - r, lv.span.width + 2 * r, lv.span.height + 2 * r) &
        cv::Rect(0, 0, lv.raw.cols, lv.raw.rows);
    blurVariance(lv.raw(region), b, &lv.tmp, &lv.blurred);
    src = lv.blurred;
    origin = region.tl();
  }
  const size_t ns = lv.padded;
  float* sd = lv.sd.data();
  for (const TrackerLevel::Run& run : lv.runs) {
    const int k = run.first;
    lineariseRun(src.ptr<float>(run.row - origin.y) + (run.col - origin.x), static_cast<long>(src.step1()),
                 &lv.xs[k], &lv.ys[k], run.length, &lv.T[k], &lv.L[k], sd + k, sd + ns + k, sd + 2 * ns + k,
                 sd + 3 * ns + k, sd + 4 * ns + k);
  }
  lv.lin_b = b;
  kernelMoments(b, &lv.noise_A, &lv.noise_B);
}

void TemplateTracker::Impl::prepareFrame(const cv::Mat& image, const Vec5& predicted) {
  const Eigen::Vector2d centre = c0 + predicted.segment<2>(1);
  const int W = floorTo(image.cols, align), H = floorTo(image.rows, align);
  int x0 = floorTo(static_cast<int>(std::lround(centre.x())) - roi_size.width / 2, align);
  int y0 = floorTo(static_cast<int>(std::lround(centre.y())) - roi_size.height / 2, align);
  x0 = std::clamp(x0, 0, W - roi_size.width);
  y0 = std::clamp(y0, 0, H - roi_size.height);
  image(cv::Rect(cv::Point(x0, y0), roi_size)).convertTo(pyramid[0].frame, CV_32F);
  for (int l = 0; l < levels; ++l) {
    TrackerLevel& lv = pyramid[l];
    if (l > 0) binImage(pyramid[l - 1].frame, 1, &lv.frame);
    lv.frame_origin = cv::Point(x0 >> l, y0 >> l);
    lv.frame_a = -1;
  }
}

const cv::Mat& TemplateTracker::Impl::frameFor(TrackerLevel& lv, double a) {
  if (a <= 0) return lv.frame;
  if (lv.frame_a < 0 || std::fabs(lv.frame_a - a) > threshold(a, lv.step)) {
    blurVariance(lv.frame, a, &lv.frame_tmp, &lv.frame_blurred);
    lv.frame_a = a;
  }
  return lv.frame_blurred;
}

// Gauss-Newton at one level from *p (full-resolution units); returns the number of steps. At the finest
// level it also fills the residual statistics and the weighted Hessian.
int TemplateTracker::Impl::runLevel(TrackerLevel& lv, Vec5* p, bool fine, TrackResult* result, Mat5* hessian,
                                    double* sigma2) {
  const double step = lv.step, step2 = step * step;
  // The blur is solved for from blur_level up (held at finer levels): binning halves the noise per level,
  // whose Laplacian otherwise swamps the texture's in a fast scan's frame.
  const bool blur = options.estimate_blur && (lv.index >= std::min(options.blur_level, levels - 1));
  const bool active[kNumParams] = {true, true, true, options.estimate_scale, blur};
  const size_t n = lv.xs.size();
  const double vmax = options.max_blur_sigma * options.max_blur_sigma;
  int it = 0;
  for (; it < options.max_iterations; ++it) {
    // The linearisation point: blur the template (v > 0) or the frame (v < 0) by |v|.
    const double v = (*p)(4) / step2;
    // Within the threshold of the blur in use the linear term carries the difference (no re-blur).
    const double b = std::max(v, 0.0), a = std::max(-v, 0.0);
    if (lv.lin_b < 0 || std::fabs(lv.lin_b - b) > threshold(b, step)) linearise(lv, b);
    const bool blur_frame = a > options.relinearize_variance / step2;
    const cv::Mat& frame = frameFor(lv, blur_frame ? a : 0);
    const double v_lin = lv.lin_b - (blur_frame ? lv.frame_a : 0);
    const float dv = static_cast<float>(v - v_lin);

    const double s = std::exp((*p)(3)), c = s * std::cos((*p)(0)), sn = s * std::sin((*p)(0));
    const double ox = lv.c0.x() + (*p)(1) / step - lv.frame_origin.x;
    const double oy = lv.c0.y() + (*p)(2) / step - lv.frame_origin.y;
    const int count = static_cast<int>(n);
    const double whole_x = std::floor(ox), whole_y = std::floor(oy);
    const SampleFrame sf{frame.ptr<float>(0),
                         static_cast<long>(frame.step1()),
                         static_cast<int>(whole_x),
                         static_cast<int>(whole_y),
                         frame.cols - 2,
                         frame.rows - 2,
                         static_cast<float>(ox - whole_x),
                         static_cast<float>(oy - whole_y),
                         static_cast<float>(c),
                         static_cast<float>(sn)};
    const long inside = sampleResiduals(sf, lv.xs.data(), lv.ys.data(), lv.T.data(), lv.L.data(), 0.5f * dv,
                                        count, lv.e.data(), lv.in.data());
    if (inside < kNumParams * 4) break;
    const double scale = std::max(madStd(lv.e.data(), lv.in.data(), count, &mad_buf, &mad_keys), 1e-3);
    const double robust_k = options.robust == TrackerLoss::kTukey ? options.tukey_c : options.huber_k;
    double sums[kSums];
    accumulateNormal(options.robust, options.estimate_scale, lv.e.data(), lv.in.data(), lv.sd.data(),
                     lv.padded, lv.padded, static_cast<float>(1 / scale), static_cast<float>(robust_k), sums);
    Mat5 H;
    Vec5 g;
    for (int r = 0, q = 0; r < kNumParams; ++r) {
      for (int col = r; col < kNumParams; ++col) H(r, col) = sums[q++];
      g(r) = sums[15 + r];
    }
    const double sw = sums[20], swe2 = sums[21];
    if (blur) {
      // Blurring the template also removes its noise, which lowers the SSD by sigma_T^2 sum (K^2) for the
      // template-side kernel K = g + c lap(g): a pull towards blurring the template that is no defocus.
      // The gradient of that expected term is taken out (the Hessian is kept: it stays positive).
      const double c = 0.5 * dv, sT = template_noise / step;
      g(4) += 0.5 * sw * sT * sT * (lv.noise_A + c * lv.noise_B);
    }
    for (int r = 0; r < kNumParams; ++r) {
      for (int k = 0; k < r; ++k) H(r, k) = H(k, r);
      if (!active[r]) {
        H.row(r).setZero();
        H.col(r).setZero();
        H(r, r) = 1;
        g(r) = 0;
      }
    }
    if (fine) {
      int np = 0;
      for (bool on : active) np += on;
      *hessian = H;
      *sigma2 = sw > np ? swe2 / (sw - np) : 0;
      result->residual_std = scale;
      result->residual_rms = sw > 0 ? std::sqrt(swe2 / sw) : 0;
      result->visible_fraction = static_cast<double>(inside) / static_cast<double>(n);
    }
    const Vec5 d = H.ldlt().solve(g);
    if (!d.allFinite()) break;
    // p <- p o dp^-1 (inverse compositional), in level units for t, then back to full resolution.
    const double ds = std::exp(d(3));
    (*p)(3) -= d(3);
    (*p)(0) -= d(0);
    const double s_new = s / ds, cn = s_new * std::cos((*p)(0)), sn_new = s_new * std::sin((*p)(0));
    (*p)(1) -= step * (cn * d(1) - sn_new * d(2));
    (*p)(2) -= step * (sn_new * d(1) + cn * d(2));
    (*p)(4) = std::clamp((*p)(4) + step2 * d(4), -vmax, vmax);
    const double motion = std::fabs(d(0)) * lv.radius + std::hypot(d(1), d(2)) + std::fabs(d(3)) * lv.radius;
    if (motion < options.convergence_px && std::fabs(d(4)) < options.convergence_px) {
      ++it;
      break;
    }
  }
  return it;
}

TemplateTracker::TemplateTracker(const TemplateTrackerOptions& options) : impl_(std::make_unique<Impl>()) {
  options.validate();
  impl_->options = options;
}
TemplateTracker::~TemplateTracker() = default;
TemplateTracker::TemplateTracker(TemplateTracker&&) noexcept = default;
TemplateTracker& TemplateTracker::operator=(TemplateTracker&&) noexcept = default;

void TemplateTracker::initialize(const cv::Mat& image, const cv::Rect& rect) {
  checkImage(image, "TemplateTracker::initialize");
  if (rect.width < 8 || rect.height < 8)
    throw Error("TemplateTracker::initialize: the template needs 8x8 px");
  if (rect.x < 2 || rect.y < 2 || rect.x + rect.width > image.cols - 2 ||
      rect.y + rect.height > image.rows - 2)
    throw Error("TemplateTracker::initialize: the template must lie 2 px inside the image");
  Impl& m = *impl_;
  m.rect = rect;
  m.c0 = Eigen::Vector2d(rect.x + 0.5 * (rect.width - 1), rect.y + 0.5 * (rect.height - 1));
  m.image_size = image.size();
  m.image_type = image.type();
  m.setupLevels(image);
  m.state.setZero();
  m.previous.setZero();
  m.has_previous = false;
  m.initialized = true;
}

void TemplateTracker::initialize(const vpImage<unsigned char>& image, const cv::Rect& rect) {
  initialize(wrap(image), rect);
}

bool TemplateTracker::initialized() const {
  return impl_->initialized;
}

TrackResult TemplateTracker::track(const vpImage<unsigned char>& image) {
  return track(wrap(image));
}

TrackResult TemplateTracker::track(const cv::Mat& image) {
  Impl& m = *impl_;
  if (!m.initialized) throw Error("TemplateTracker::track: initialize() first");
  checkImage(image, "TemplateTracker::track");
  if (image.size() != m.image_size || image.type() != m.image_type)
    throw Error("TemplateTracker::track: the frame's size or type differs from the first frame's");
  const TemplateTrackerOptions& o = m.options;
  Vec5 p = m.state;
  if (o.predict_motion && m.has_previous) p.head<3>() += m.state.head<3>() - m.previous.head<3>();
  m.prepareFrame(image, p);

  TrackResult result;
  Mat5 H = Mat5::Identity();
  double sigma2 = 0;
  for (int l = m.levels - 1; l >= 0; --l) {
    const int steps = m.runLevel(m.pyramid[l], &p, l == 0, &result, &H, &sigma2);
    result.iterations += steps;
    if (l == 0) result.fine_iterations = steps;
  }
  const double v = p(4);
  result.warp = {p(0), p(1), p(2), std::exp(p(3))};
  result.variance_px2 = v;
  result.sigma_px = v >= 0 ? std::sqrt(v) : -std::sqrt(-v);

  // Covariance of the composed parameters: the IC step d maps to p through diag(-1, -sR, -1, 1).
  const bool active[kNumParams] = {true, true, true, o.estimate_scale, o.estimate_blur && m.blurLevel() == 0};
  Mat5 Hinv = H.ldlt().solve(Mat5::Identity());
  Mat5 M = Mat5::Zero();
  const double s = result.warp.scale, c = std::cos(p(0)), sn = std::sin(p(0));
  M(0, 0) = -1;
  M.block<2, 2>(1, 1) << -s * c, s * sn, -s * sn, -s * c;
  M(3, 3) = -1;
  M(4, 4) = 1;
  result.covariance = sigma2 * M * Hinv * M.transpose();
  for (int r = 0; r < kNumParams; ++r)
    if (!active[r]) {
      result.covariance.row(r).setZero();
      result.covariance.col(r).setZero();
    }
  const double std_v = std::sqrt(std::max(result.covariance(4, 4), 0.0));
  result.sigma_std_px = std_v / (2 * std::sqrt(std::max(std::fabs(v), std_v) + 1e-300));

  // The information: the normalised Hessian's smallest eigenvalue over the estimated parameters.
  Vec5 dscale;
  for (int r = 0; r < kNumParams; ++r) dscale(r) = H(r, r) > 0 ? 1 / std::sqrt(H(r, r)) : 0;
  const Mat5 N = dscale.asDiagonal() * H * dscale.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Mat5> eig(N, Eigen::EigenvaluesOnly);
  result.information = eig.eigenvalues()(0);

  // The noise a perfect match leaves: the frame's (measured where the template is) and the template's,
  // each through the blur applied to it.
  const TrackerLevel& fine = m.pyramid[0];
  const Eigen::Vector2d centre = m.c0 + p.segment<2>(1);
  const cv::Rect around(static_cast<int>(centre.x()) - m.rect.width / 2 - fine.frame_origin.x,
                        static_cast<int>(centre.y()) - m.rect.height / 2 - fine.frame_origin.y, m.rect.width,
                        m.rect.height);
  const double frame_noise = noiseStd(fine.frame, around, 2) * noiseGain(std::max(-v, 0.0));
  const double template_noise = m.template_noise * noiseGain(std::max(v, 0.0));
  result.noise_std = std::hypot(frame_noise, template_noise);
  const double ratio = result.residual_std / std::max(result.noise_std, 1e-6);
  result.confidence = std::clamp((o.max_residual_ratio - ratio) / (o.max_residual_ratio - 1), 0.0, 1.0) *
                      result.visible_fraction;

  if (result.visible_fraction < o.min_visible_fraction)
    result.status = TrackStatus::kLeftImage;
  else if (!(result.information >= o.min_information) || !p.allFinite())
    result.status = TrackStatus::kDegenerate;
  else if (ratio > o.max_residual_ratio &&
           result.residual_std > o.max_residual_contrast * m.template_contrast)
    result.status = TrackStatus::kLost;
  else if (result.fine_iterations >= o.max_iterations)
    result.status = TrackStatus::kNotConverged;
  else
    result.status = TrackStatus::kTracked;

  if (result.ok()) {
    m.previous = m.state;
    m.state = p;
    m.has_previous = true;
  } else {
    m.previous = m.state;  // keep the last good estimate, forget the velocity
  }
  return result;
}

void TemplateTracker::reset(const TemplateWarp& warp, double sigma_px) {
  if (!(warp.scale > 0)) throw Error("TemplateTracker::reset: the scale must be positive");
  Impl& m = *impl_;
  m.state << warp.theta, warp.tx, warp.ty, std::log(warp.scale), sigma_px * std::fabs(sigma_px);
  m.previous = m.state;
  m.has_previous = false;
}

const TemplateTrackerOptions& TemplateTracker::options() const {
  return impl_->options;
}
const cv::Rect& TemplateTracker::templateRect() const {
  return impl_->rect;
}
Eigen::Vector2d TemplateTracker::templateCentre() const {
  return impl_->c0;
}
int TemplateTracker::pyramidLevels() const {
  return impl_->levels;
}
int TemplateTracker::templatePointCount() const {
  return impl_->pyramid.empty() ? 0 : static_cast<int>(impl_->pyramid[0].xs.size());
}

void templateResidual(const cv::Mat& first, const cv::Rect& rect, const cv::Mat& frame,
                      const TemplateWarp& warp, double sigma_px, Eigen::VectorXd* residual,
                      Eigen::MatrixXd* jacobian) {
  checkImage(first, "templateResidual");
  checkImage(frame, "templateResidual");
  if (!residual) throw Error("templateResidual: no residual output");
  const double b = sigma_px > 0 ? sigma_px * sigma_px : 0, a = sigma_px < 0 ? sigma_px * sigma_px : 0;
  const int m = static_cast<int>(std::ceil(3 * std::fabs(sigma_px))) + 2;
  const cv::Rect region = cv::Rect(rect.x - m, rect.y - m, rect.width + 2 * m, rect.height + 2 * m) &
                          cv::Rect(0, 0, first.cols, first.rows);
  cv::Mat tmp, Tb, Ia;
  blurVariance(asFloat(first(region)), b, &tmp, &Tb);
  blurVariance(asFloat(frame), a, &tmp, &Ia);
  cv::Mat gx(Ia.size(), CV_32F, 0.f), gy(Ia.size(), CV_32F, 0.f), lap(Ia.size(), CV_32F, 0.f);
  for (int y = 1; y < Ia.rows - 1; ++y)
    for (int x = 1; x < Ia.cols - 1; ++x) {
      const float c = Ia.at<float>(y, x), l = Ia.at<float>(y, x - 1), r = Ia.at<float>(y, x + 1);
      const float u = Ia.at<float>(y - 1, x), d = Ia.at<float>(y + 1, x);
      gx.at<float>(y, x) = 0.5f * (r - l);
      gy.at<float>(y, x) = 0.5f * (d - u);
      lap.at<float>(y, x) = l + r + u + d - 4 * c;
    }
  const Eigen::Vector2d c0(rect.x + 0.5 * (rect.width - 1), rect.y + 0.5 * (rect.height - 1));
  const long n = static_cast<long>(rect.width) * rect.height;
  residual->setZero(n);
  if (jacobian) jacobian->setZero(n, 4);
  const double c = std::cos(warp.theta), s = std::sin(warp.theta);
  long k = 0;
  for (int i = rect.y; i < rect.y + rect.height; ++i)
    for (int j = rect.x; j < rect.x + rect.width; ++j, ++k) {
      const Eigen::Vector2d x(j - c0.x(), i - c0.y());
      const Eigen::Vector2d u = warp.map(c0, x);
      float value = 0, ix = 0, iy = 0, il = 0;
      if (!sample(Ia, u.x(), u.y(), &value)) continue;
      const int col = j - region.x, row = i - region.y;
      const float* tp = Tb.ptr<float>(row) + col;
      (*residual)(k) = value - tp[0];
      if (!jacobian) continue;
      sample(gx, u.x(), u.y(), &ix);
      sample(gy, u.x(), u.y(), &iy);
      sample(lap, u.x(), u.y(), &il);
      const double dux = warp.scale * (-s * x.x() - c * x.y()), duy = warp.scale * (c * x.x() - s * x.y());
      (*jacobian)(k, 0) = ix * dux + iy * duy;
      (*jacobian)(k, 1) = ix;
      (*jacobian)(k, 2) = iy;
      const int cols = static_cast<int>(Tb.step1());
      const double lap_t = tp[1] + tp[-1] + tp[cols] + tp[-cols] - 4 * tp[0];
      (*jacobian)(k, 3) = sigma_px > 0 ? -sigma_px * lap_t : sigma_px < 0 ? sigma_px * il : 0.0;
    }
}

}  // namespace semvs
