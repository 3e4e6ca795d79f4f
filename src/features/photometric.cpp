#include "semvs/features/photometric.hpp"

#include "semvs/core/status.hpp"
#include "semvs/features/defocus.hpp"

#include <opencv2/imgproc.hpp>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace semvs {
namespace {

// ViSP's derivative filter taps (vpImageFilter::derivativeFilterX), applied as ViSP does.
template <class T>
inline double derivativeAlongRow(const T* p) {
  return (2047.0 * (static_cast<double>(p[1]) - static_cast<double>(p[-1])) +
          913.0 * (static_cast<double>(p[2]) - static_cast<double>(p[-2])) +
          112.0 * (static_cast<double>(p[3]) - static_cast<double>(p[-3]))) /
         8418.0;
}

template <class T>
inline double derivativeAlongColumn(const T* p, std::ptrdiff_t stride) {
  return (2047.0 * (static_cast<double>(p[stride]) - static_cast<double>(p[-stride])) +
          913.0 * (static_cast<double>(p[2 * stride]) - static_cast<double>(p[-2 * stride])) +
          112.0 * (static_cast<double>(p[3 * stride]) - static_cast<double>(p[-3 * stride]))) /
         8418.0;
}

// Single-precision version for the hot loops (same taps).
inline float derivativeF(const float* p, std::ptrdiff_t stride) {
  return (2047.0f * (p[stride] - p[-stride]) + 913.0f * (p[2 * stride] - p[-2 * stride]) +
          112.0f * (p[3 * stride] - p[-3 * stride])) *
         (1.0f / 8418.0f);
}

void checkImage(const cv::Mat& image, const char* what) {
  if (image.empty()) throw Error(std::string("photometric feature: empty ") + what + " image");
  if (image.channels() != 1 || (image.depth() != CV_8U && image.depth() != CV_32F))
    throw Error(std::string("photometric feature: ") + what + " image must be CV_8U or CV_32F, one channel");
}

// The basis phi = [Ix, Ix x, Ix y, Iy, Iy x, Iy y] spans every parallel row: L = C phi with C from the
// plane Z = A + B x + C y. J^T J = C (sum phi phi^T) C^T and J^T e = C sum(phi e), so the pass only
// accumulates moments; (y is constant along a row, so per pixel only the powers of x are needed).
Eigen::Matrix<double, 6, 6> parallelBasisToRows(const DepthPlane& p) {
  Eigen::Matrix<double, 6, 6> C = Eigen::Matrix<double, 6, 6>::Zero();
  C(0, 0) = 1;                                     // vx: Ix
  C(1, 3) = 1;                                     // vy: Iy
  C(3, 3) = -p.a, C(3, 4) = -p.b, C(3, 5) = -p.c;  // wx: -Iy Z
  C(4, 0) = p.a, C(4, 1) = p.b, C(4, 2) = p.c;     // wy: Ix Z
  C(5, 4) = 1, C(5, 2) = -1;                       // wz: Iy x - Ix y
  return C;
}

// Moments of the gradient products over one row, to be weighted by 1, y, y^2 at the end of the row.
struct RowMoments {
  double xx0 = 0, xx1 = 0, xx2 = 0;  // sum Ix^2 {1, x, x^2}
  double xy0 = 0, xy1 = 0, xy2 = 0;  // sum Ix Iy {...}
  double yy0 = 0, yy1 = 0, yy2 = 0;  // sum Iy^2 {...}
  double ex0 = 0, ex1 = 0;           // sum Ix e {1, x}
  double ey0 = 0, ey1 = 0;           // sum Iy e {1, x}
  double ee = 0;
  long n = 0;
};

struct ImageMoments {
  Eigen::Matrix<double, 6, 6> Phi = Eigen::Matrix<double, 6, 6>::Zero();   // sum phi phi^T
  Eigen::Matrix<double, 6, 1> phie = Eigen::Matrix<double, 6, 1>::Zero();  // sum phi e
  double ee = 0;
  long n = 0;

  void addRow(const RowMoments& r, double y, bool with_jtj) {
    const double y2 = y * y;
    if (with_jtj) {
      // phi = [Ix, Ix x, Ix y, Iy, Iy x, Iy y]: entry (i, j) = sum g_i g_j m_i m_j.
      auto fill = [&](int gi, int gj, double s0, double s1, double s2) {
        // monomials m = {1, x, y}: products 1, x, y, x^2, xy, y^2 from the row sums.
        const double m[3][3] = {{s0, s1, y * s0}, {s1, s2, y * s1}, {y * s0, y * s1, y2 * s0}};
        for (int a = 0; a < 3; ++a)
          for (int b = 0; b < 3; ++b) Phi(3 * gi + a, 3 * gj + b) += m[a][b];
      };
      fill(0, 0, r.xx0, r.xx1, r.xx2);
      fill(0, 1, r.xy0, r.xy1, r.xy2);
      fill(1, 1, r.yy0, r.yy1, r.yy2);
    }
    phie(0) += r.ex0, phie(1) += r.ex1, phie(2) += y * r.ex0;
    phie(3) += r.ey0, phie(4) += r.ey1, phie(5) += y * r.ey0;
    ee += r.ee;
    n += r.n;
  }

  void finish(const DepthPlane& plane, bool with_jtj, PhotometricNormalEquations* out) const {
    const Eigen::Matrix<double, 6, 6> C = parallelBasisToRows(plane);
    if (with_jtj) {
      Eigen::Matrix<double, 6, 6> P = Phi;
      P.block<3, 3>(3, 0) = P.block<3, 3>(0, 3).transpose();
      out->JtJ = C * P * C.transpose();
    }
    out->Jte = C * phie;
    out->squared_error = ee;
    out->count = n;
  }
};

// The hot row of the fused pass: sums of gx e, gx x e, gy e, gy x e, e^2 for e = c - ref. Built for AVX2
// as well as the baseline; the loader picks the clone the CPU runs (GCC function multi-versioning; not under
// ThreadSanitizer, whose instrumented ifunc resolver would run before the sanitizer is set up).
#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__) && !defined(__SANITIZE_THREAD__)
__attribute__((target_clones("avx2", "default")))
#endif
void rowMoments(const unsigned char* c, const float* ref, const float* gx, const float* gy, const float* xf, int w,
                float* out) {
  float fx0 = 0, fx1 = 0, fy0 = 0, fy1 = 0, fee = 0;
#pragma omp simd reduction(+ : fx0, fx1, fy0, fy1, fee)
  for (int j = 0; j < w; ++j) {
    const float e = static_cast<float>(c[j]) - ref[j];
    const float a = gx[j] * e, b = gy[j] * e;
    fx0 += a, fx1 += a * xf[j], fy0 += b, fy1 += b * xf[j], fee += e * e;
  }
  out[0] = fx0, out[1] = fx1, out[2] = fy0, out[3] = fy1, out[4] = fee;
}

// rowMoments on the 16-bit copies: e in 1/128 grey levels, c 128 - ref, exact in 16-bit integers (ref is at
// most 32767); the gradients in their rows' steps. The caller scales the sums back.
void rowMoments16Scalar(const unsigned char* c, const std::uint16_t* ref, const std::int16_t* gx,
                        const std::int16_t* gy, const float* xf, int j, int w, float* out) {
  float fx0 = 0, fx1 = 0, fy0 = 0, fy1 = 0, fee = 0;
  for (; j < w; ++j) {
    const float e = static_cast<float>(128 * static_cast<int>(c[j]) - static_cast<int>(ref[j]));
    const float a = static_cast<float>(gx[j]) * e, b = static_cast<float>(gy[j]) * e;
    fx0 += a, fx1 += a * xf[j], fy0 += b, fy1 += b * xf[j], fee += e * e;
  }
  out[0] = fx0, out[1] = fx1, out[2] = fy0, out[3] = fy1, out[4] = fee;
}
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
// Written out: GCC 12 vectorizes the loop above in 128-bit halves and spills its sums to the stack (the
// row then costs more than the memory it reads). 16 pixels a step, e in 16 bits, each half in floats.
__attribute__((target("avx2,fma"))) inline float horizontalSum(__m256 v) {
  __m128 h = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  h = _mm_add_ps(h, _mm_movehl_ps(h, h));
  return _mm_cvtss_f32(_mm_add_ss(h, _mm_movehdup_ps(h)));
}
#define SEMVS_LO_PS(v) _mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(_mm256_castsi256_si128(v)))
#define SEMVS_HI_PS(v) _mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(_mm256_extracti128_si256(v, 1)))
__attribute__((target("avx2,fma"))) void rowMoments16Avx2(const unsigned char* c, const std::uint16_t* ref,
                                                          const std::int16_t* gx, const std::int16_t* gy,
                                                          const float* xf, int w, float* out) {
  __m256 fx0 = _mm256_setzero_ps(), fx1 = fx0, fy0 = fx0, fy1 = fx0, fee = fx0;
  int j = 0;
  for (; j + 16 <= w; j += 16) {
    const __m256i c128 =
        _mm256_slli_epi16(_mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(c + j))), 7);
    const __m256i e16 = _mm256_sub_epi16(c128, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(ref + j)));
    const __m256i gx16 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(gx + j));
    const __m256i gy16 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(gy + j));
    const __m256 e_lo = SEMVS_LO_PS(e16), e_hi = SEMVS_HI_PS(e16);
    const __m256 x_lo = _mm256_loadu_ps(xf + j), x_hi = _mm256_loadu_ps(xf + j + 8);
    const __m256 a_lo = _mm256_mul_ps(SEMVS_LO_PS(gx16), e_lo), a_hi = _mm256_mul_ps(SEMVS_HI_PS(gx16), e_hi);
    const __m256 b_lo = _mm256_mul_ps(SEMVS_LO_PS(gy16), e_lo), b_hi = _mm256_mul_ps(SEMVS_HI_PS(gy16), e_hi);
    fx0 = _mm256_add_ps(fx0, _mm256_add_ps(a_lo, a_hi));
    fx1 = _mm256_fmadd_ps(a_lo, x_lo, _mm256_fmadd_ps(a_hi, x_hi, fx1));
    fy0 = _mm256_add_ps(fy0, _mm256_add_ps(b_lo, b_hi));
    fy1 = _mm256_fmadd_ps(b_lo, x_lo, _mm256_fmadd_ps(b_hi, x_hi, fy1));
    fee = _mm256_fmadd_ps(e_lo, e_lo, _mm256_fmadd_ps(e_hi, e_hi, fee));
  }
  rowMoments16Scalar(c, ref, gx, gy, xf, j, w, out);
  out[0] += horizontalSum(fx0), out[1] += horizontalSum(fx1), out[2] += horizontalSum(fy0);
  out[3] += horizontalSum(fy1), out[4] += horizontalSum(fee);
}
#undef SEMVS_LO_PS
#undef SEMVS_HI_PS
// Asked once, on first use (not in a static initializer, which could run before the CPU model is read).
bool hasAvx2Fma() {
  static const bool yes =
      (__builtin_cpu_init(), __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma"));
  return yes;
}

// The coarse rungs' row (the current or the mean gradient, no mask) in AVX2 single precision: the gradient
// with derivativeF's taps, then the fourteen moments in eight float lanes per row, summed in double across
// the rows (as the finest rung's pass sums its five). A lane holds about w / 8 terms, so a row's sum is
// within (w / 8 + 8) 2^-24 of the sum of its terms' magnitudes: 4e-6 at w = 500, far below what the frame's
// noise moves J^T e by. The double loop spent 37 % of a level-1 iteration here, in four lanes. Three loops
// over the row (the gradient, J^T J's sums, J^T e's), so that each one's sums and constants stay in
// registers; gx, gy hold the row's gradient between them (x in xs_scale units: xf).
struct FloatRowMoments {
  float xx0 = 0, xx1 = 0, xx2 = 0, xy0 = 0, xy1 = 0, xy2 = 0, yy0 = 0, yy1 = 0, yy2 = 0;
  float ex0 = 0, ex1 = 0, ey0 = 0, ey1 = 0, ee = 0;
  bool finite() const {  // an inf or a NaN anywhere makes the sum inf or NaN
    return std::isfinite(xx0 + xx1 + xx2 + xy0 + xy1 + xy2 + yy0 + yy1 + yy2 + ex0 + ex1 + ey0 + ey1 + ee);
  }
};
// The derivative's taps with the pixel scale and the mean's half folded in: k[0..2] for 1, 2, 3 pixels.
struct GradientTaps {
  float k[3];
  explicit GradientTaps(float scale) {
    const float t[3] = {2047.0f, 913.0f, 112.0f};
    for (int i = 0; i < 3; ++i) k[i] = scale * t[i] * (1.0f / 8418.0f);
  }
  float at(const float* p, std::ptrdiff_t s) const {
    return k[0] * (p[s] - p[-s]) + k[1] * (p[2 * s] - p[-2 * s]) + k[2] * (p[3 * s] - p[-3 * s]);
  }
};
__attribute__((target("avx2,fma"))) inline __m256 derivativeAvx2(const float* p, std::ptrdiff_t s,
                                                                 const __m256* k) {
  const __m256 d1 = _mm256_sub_ps(_mm256_loadu_ps(p + s), _mm256_loadu_ps(p - s));
  const __m256 d2 = _mm256_sub_ps(_mm256_loadu_ps(p + 2 * s), _mm256_loadu_ps(p - 2 * s));
  const __m256 d3 = _mm256_sub_ps(_mm256_loadu_ps(p + 3 * s), _mm256_loadu_ps(p - 3 * s));
  return _mm256_fmadd_ps(k[0], d1, _mm256_fmadd_ps(k[1], d2, _mm256_mul_ps(k[2], d3)));
}
__attribute__((target("avx2,fma"))) void rowMomentsGradientAvx2(const float* c, const float* ref,
                                                                const float* dgx, const float* dgy,
                                                                const float* xf, int w, std::ptrdiff_t stride,
                                                                float px, float py, bool mean, float* gx,
                                                                float* gy, FloatRowMoments* out) {
  const float share = mean ? 0.5f : 1.0f;  // of the current gradient; the desired one's is 1 - share
  const GradientTaps tx(share * px), ty(share * py);
  const __m256 kx[3] = {_mm256_set1_ps(tx.k[0]), _mm256_set1_ps(tx.k[1]), _mm256_set1_ps(tx.k[2])};
  const __m256 ky[3] = {_mm256_set1_ps(ty.k[0]), _mm256_set1_ps(ty.k[1]), _mm256_set1_ps(ty.k[2])};
  const int wv = w & ~7;
  if (mean) {
    const __m256 half = _mm256_set1_ps(0.5f);
    for (int j = 0; j < wv; j += 8) {
      _mm256_storeu_ps(gx + j, _mm256_fmadd_ps(half, _mm256_loadu_ps(dgx + j), derivativeAvx2(c + j, 1, kx)));
      _mm256_storeu_ps(gy + j,
                       _mm256_fmadd_ps(half, _mm256_loadu_ps(dgy + j), derivativeAvx2(c + j, stride, ky)));
    }
  } else {
    for (int j = 0; j < wv; j += 8) {
      _mm256_storeu_ps(gx + j, derivativeAvx2(c + j, 1, kx));
      _mm256_storeu_ps(gy + j, derivativeAvx2(c + j, stride, ky));
    }
  }
  for (int j = wv; j < w; ++j) {  // the row's last w % 8 pixels
    gx[j] = tx.at(c + j, 1) + (mean ? 0.5f * dgx[j] : 0.0f);
    gy[j] = ty.at(c + j, stride) + (mean ? 0.5f * dgy[j] : 0.0f);
  }
  __m256 xx0 = _mm256_setzero_ps(), xx1 = xx0, xx2 = xx0, xy0 = xx0, xy1 = xx0, xy2 = xx0, yy0 = xx0,
         yy1 = xx0, yy2 = xx0;
  for (int j = 0; j < wv; j += 8) {
    const __m256 a = _mm256_loadu_ps(gx + j), b = _mm256_loadu_ps(gy + j);
    const __m256 x = _mm256_loadu_ps(xf + j), x2 = _mm256_mul_ps(x, x);
    const __m256 xx = _mm256_mul_ps(a, a), xy = _mm256_mul_ps(a, b), yy = _mm256_mul_ps(b, b);
    xx0 = _mm256_add_ps(xx0, xx), xx1 = _mm256_fmadd_ps(xx, x, xx1), xx2 = _mm256_fmadd_ps(xx, x2, xx2);
    xy0 = _mm256_add_ps(xy0, xy), xy1 = _mm256_fmadd_ps(xy, x, xy1), xy2 = _mm256_fmadd_ps(xy, x2, xy2);
    yy0 = _mm256_add_ps(yy0, yy), yy1 = _mm256_fmadd_ps(yy, x, yy1), yy2 = _mm256_fmadd_ps(yy, x2, yy2);
  }
  __m256 ex0 = _mm256_setzero_ps(), ex1 = ex0, ey0 = ex0, ey1 = ex0, ee = ex0;
  for (int j = 0; j < wv; j += 8) {
    const __m256 e = _mm256_sub_ps(_mm256_loadu_ps(c + j), _mm256_loadu_ps(ref + j));
    const __m256 x = _mm256_loadu_ps(xf + j);
    const __m256 a = _mm256_mul_ps(_mm256_loadu_ps(gx + j), e), b = _mm256_mul_ps(_mm256_loadu_ps(gy + j), e);
    ex0 = _mm256_add_ps(ex0, a), ex1 = _mm256_fmadd_ps(a, x, ex1);
    ey0 = _mm256_add_ps(ey0, b), ey1 = _mm256_fmadd_ps(b, x, ey1);
    ee = _mm256_fmadd_ps(e, e, ee);
  }
  FloatRowMoments& r = *out;
  r.xx0 = horizontalSum(xx0), r.xx1 = horizontalSum(xx1), r.xx2 = horizontalSum(xx2);
  r.xy0 = horizontalSum(xy0), r.xy1 = horizontalSum(xy1), r.xy2 = horizontalSum(xy2);
  r.yy0 = horizontalSum(yy0), r.yy1 = horizontalSum(yy1), r.yy2 = horizontalSum(yy2);
  r.ex0 = horizontalSum(ex0), r.ex1 = horizontalSum(ex1), r.ey0 = horizontalSum(ey0);
  r.ey1 = horizontalSum(ey1), r.ee = horizontalSum(ee);
  for (int j = wv; j < w; ++j) {
    const float a = gx[j], b = gy[j], x = xf[j], e = c[j] - ref[j];
    const float xx = a * a, xy = a * b, yy = b * b;
    r.xx0 += xx, r.xx1 += xx * x, r.xx2 += xx * x * x, r.xy0 += xy, r.xy1 += xy * x, r.xy2 += xy * x * x;
    r.yy0 += yy, r.yy1 += yy * x, r.yy2 += yy * x * x;
    r.ex0 += a * e, r.ex1 += a * e * x, r.ey0 += b * e, r.ey1 += b * e * x, r.ee += e * e;
  }
}
#endif
void rowMoments16(const unsigned char* c, const std::uint16_t* ref, const std::int16_t* gx,
                  const std::int16_t* gy, const float* xf, int w, float* out) {
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
  if (hasAvx2Fma()) return rowMoments16Avx2(c, ref, gx, gy, xf, w, out);
#endif
  rowMoments16Scalar(c, ref, gx, gy, xf, 0, w, out);
}

// The step of a row of 16-bit gradients: its largest |value| is 32767 steps (1 for a flat row).
double sixteenBitStep(const float* g, int w) {
  float m = 0;
  for (int j = 0; j < w; ++j) m = std::max(m, std::abs(g[j]));
  return m > 0 ? static_cast<double>(m) / 32767 : 1.0;
}

// The generic pass's row without a mask: the gradient the options name, per unit x and y, into gx, gy
// (double, as the per-pixel loop computes it), then the fourteen moments in double (J^T J's sums of squares
// would lose digits in single precision), in loops free of branches that the compiler vectorizes; AVX2
// clone as rowMoments.
#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__) && !defined(__SANITIZE_THREAD__)
__attribute__((target_clones("avx2", "default")))
#endif
void rowMomentsWithGradient(const float* c, const float* ref, const float* dgx, const float* dgy,
                            const double* xs, int w, std::ptrdiff_t stride, float px, float py,
                            GradientSource src, double* gx, double* gy, RowMoments* out) {
  if (src == GradientSource::kDesired) {
    for (int j = 0; j < w; ++j) gx[j] = dgx[j], gy[j] = dgy[j];
  } else if (src == GradientSource::kCurrent) {
    for (int j = 0; j < w; ++j) gx[j] = px * derivativeF(c + j, 1), gy[j] = py * derivativeF(c + j, stride);
  } else {
    for (int j = 0; j < w; ++j) {
      const float cgx = px * derivativeF(c + j, 1), cgy = py * derivativeF(c + j, stride);
      gx[j] = 0.5 * (cgx + dgx[j]), gy[j] = 0.5 * (cgy + dgy[j]);  // float sums, as the per-pixel loop
    }
  }
  // Two loops over the row (in L1 by then): the fourteen sums and their operands in one loop outnumber
  // AVX2's 16 registers and spilled to the stack; each sum is summed as it was.
  double xx0 = 0, xx1 = 0, xx2 = 0, xy0 = 0, xy1 = 0, xy2 = 0, yy0 = 0, yy1 = 0, yy2 = 0;
#pragma omp simd reduction(+ : xx0, xx1, xx2, xy0, xy1, xy2, yy0, yy1, yy2)
  for (int j = 0; j < w; ++j) {
    const double gxv = gx[j], gyv = gy[j], x = xs[j], x2 = x * x;
    const double xx = gxv * gxv, xy = gxv * gyv, yy = gyv * gyv;
    xx0 += xx, xx1 += xx * x, xx2 += xx * x2;
    xy0 += xy, xy1 += xy * x, xy2 += xy * x2;
    yy0 += yy, yy1 += yy * x, yy2 += yy * x2;
  }
  double ex0 = 0, ex1 = 0, ey0 = 0, ey1 = 0, ee = 0;
#pragma omp simd reduction(+ : ex0, ex1, ey0, ey1, ee)
  for (int j = 0; j < w; ++j) {
    const double gxv = gx[j], gyv = gy[j], x = xs[j];
    const double e = static_cast<double>(c[j]) - ref[j];
    const double a = gxv * e, b = gyv * e;
    ex0 += a, ex1 += a * x, ey0 += b, ey1 += b * x, ee += e * e;
  }
  out->xx0 = xx0, out->xx1 = xx1, out->xx2 = xx2, out->xy0 = xy0, out->xy1 = xy1, out->xy2 = xy2;
  out->yy0 = yy0, out->yy1 = yy1, out->yy2 = yy2, out->ex0 = ex0, out->ex1 = ex1, out->ey0 = ey0;
  out->ey1 = ey1, out->ee = ee, out->n = w;
}

// The kernel cv::GaussianBlur(Size(0, 0), sigma) takes for a float image: 8 sigma + 1 taps, rounded to odd.
std::vector<float> gaussianBlurKernel(double sigma) {
  const int taps = cvRound(sigma * 4 * 2 + 1) | 1;
  const cv::Mat k = cv::getGaussianKernel(taps, sigma, CV_32F);
  return std::vector<float>(k.ptr<float>(), k.ptr<float>() + taps);
}

}  // namespace

double derivativeX(const cv::Mat& image, int row, int col) {
  if (image.depth() == CV_8U) return derivativeAlongRow(image.ptr<unsigned char>(row) + col);
  return derivativeAlongRow(image.ptr<float>(row) + col);
}

double derivativeY(const cv::Mat& image, int row, int col) {
  if (image.depth() == CV_8U)
    return derivativeAlongColumn(image.ptr<unsigned char>(row) + col,
                                 static_cast<std::ptrdiff_t>(image.step1()));
  return derivativeAlongColumn(image.ptr<float>(row) + col, static_cast<std::ptrdiff_t>(image.step1()));
}

DepthPlane DepthPlane::constant(double Z, CameraModelKind kind) {
  if (!(Z > 0)) throw Error("DepthPlane::constant: Z must be positive");
  return kind == CameraModelKind::kParallel ? DepthPlane{Z, 0, 0} : DepthPlane{1.0 / Z, 0, 0};
}

DepthPlane DepthPlane::fromPose(const vpHomogeneousMatrix& cMs, CameraModelKind kind) {
  // Plane n . X = d with n the sample's z axis in c and d = n . t.
  const double nx = cMs[0][2], ny = cMs[1][2], nz = cMs[2][2];
  const double d = nx * cMs[0][3] + ny * cMs[1][3] + nz * cMs[2][3];
  if (std::abs(nz) < 1e-6) throw Error("DepthPlane::fromPose: the sample plane is seen edge-on");
  if (kind == CameraModelKind::kParallel) return {d / nz, -nx / nz, -ny / nz};
  if (!(std::abs(d) > 0)) throw Error("DepthPlane::fromPose: the plane passes through the projection centre");
  return {nz / d, nx / d, ny / d};
}

double DepthPlane::depth(double x, double y, CameraModelKind kind) const {
  const double v = a + b * x + c * y;
  return kind == CameraModelKind::kParallel ? v : 1.0 / v;
}

void PhotometricOptions::validate() const {
  if (border < 3) throw Error("PhotometricOptions.border: must be >= 3 (the derivative filter has 7 taps)");
  if (!(smoothing_sigma >= 0)) throw Error("PhotometricOptions.smoothing_sigma: must be >= 0");
  if (!mask.empty() && mask.type() != CV_8UC1) throw Error("PhotometricOptions.mask: must be CV_8UC1");
  if (roi.width < 0 || roi.height < 0) throw Error("PhotometricOptions.roi: negative size");
}

double FeatureEquations::rmsError() const {
  return count > 0 ? std::sqrt(squared_error / static_cast<double>(count)) : 0.0;
}

PhotometricReference::PhotometricReference(const cv::Mat& desired, const CameraModel& camera,
                                           const DepthPlane& plane, const PhotometricOptions& options)
    : options_(options), camera_(camera), plane_(plane) {
  options_.validate();
  checkImage(desired, "desired");
  camera.validate();
  if (static_cast<unsigned>(desired.cols) != camera.width ||
      static_cast<unsigned>(desired.rows) != camera.height)
    throw Error("PhotometricReference: the camera describes " + std::to_string(camera.width) + "x" +
                std::to_string(camera.height) + " images, the desired image is " +
                std::to_string(desired.cols) + "x" + std::to_string(desired.rows));
  const int b = options_.border;
  const cv::Rect inner(b, b, desired.cols - 2 * b, desired.rows - 2 * b);
  if (inner.width <= 0 || inner.height <= 0)
    throw Error("PhotometricReference: the image is smaller than twice the border");
  region_ = options_.roi.area() > 0 ? (options_.roi & inner) : inner;
  if (region_.area() <= 0) throw Error("PhotometricReference: the region of interest is outside the image");
  if (!options_.mask.empty()) {
    if (options_.mask.size() != desired.size())
      throw Error("PhotometricReference: the mask must have the image's size");
    mask_ = options_.mask(region_).clone();
  }

  if (options_.smoothing_sigma > 0) {
    blur_kernel_ = gaussianBlurKernel(options_.smoothing_sigma);
    smooth(desired, &blur_rows_, &desired_);  // 8-bit or float, as the current frames
  } else {
    desired.convertTo(desired_, CV_32F);
  }

  xs_.resize(region_.width);
  ys_.resize(region_.height);
  for (int j = 0; j < region_.width; ++j) xs_[j] = (region_.x + j - camera_.u0) / camera_.px;
  // x in units of the region's half width for the single-precision loop (well scaled), back in finish.
  xs_scale_ = std::max(1e-300, std::abs(xs_.front()) + std::abs(xs_.back()));
  xs_f_.resize(region_.width);
  row_gx_.resize(region_.width);
  row_gy_.resize(region_.width);
  row_gx_f_.resize(region_.width);
  row_gy_f_.resize(region_.width);
  for (int j = 0; j < region_.width; ++j) xs_f_[j] = static_cast<float>(xs_[j] / xs_scale_);
  for (int i = 0; i < region_.height; ++i) ys_[i] = (region_.y + i - camera_.v0) / camera_.py;

  gx_.create(region_.size(), CV_32F);
  gy_.create(region_.size(), CV_32F);
  for (int i = 0; i < region_.height; ++i) {
    float* gx = gx_.ptr<float>(i);
    float* gy = gy_.ptr<float>(i);
    for (int j = 0; j < region_.width; ++j) {
      gx[j] = static_cast<float>(camera_.px * derivativeX(desired_, region_.y + i, region_.x + j));
      gy[j] = static_cast<float>(camera_.py * derivativeY(desired_, region_.y + i, region_.x + j));
    }
  }

  // J^T J of the desired gradient, once (the current image does not enter it).
  PhotometricNormalEquations eq;
  if (camera_.kind == CameraModelKind::kParallel) {
    GradientSource saved = options_.gradient;
    options_.gradient = GradientSource::kDesired;
    accumulateParallelGeneric(desired_, &eq);
    options_.gradient = saved;
  } else {
    GradientSource saved = options_.gradient;
    options_.gradient = GradientSource::kDesired;
    accumulatePerspective(desired_, &eq);
    options_.gradient = saved;
  }
  desired_JtJ_ = eq.JtJ;

  if (options_.sixteen_bit_desired && options_.gradient == GradientSource::kDesired && mask_.empty() &&
      camera_.kind == CameraModelKind::kParallel)
    makeSixteenBitCopies();
}

void PhotometricReference::makeSixteenBitCopies() {
  // At most 32767 / 128 grey levels, so that 128 c - ref fits 16 bits; NaN fails too.
  for (int i = 0; i < region_.height; ++i) {
    const float* ref = desired_.ptr<float>(region_.y + i) + region_.x;
    for (int j = 0; j < region_.width; ++j)
      if (!(ref[j] >= 0 && ref[j] <= 32767.0f / 128)) return;
  }
  ref16_.create(region_.size(), CV_16U);
  gx16_.create(region_.size(), CV_16S);
  gy16_.create(region_.size(), CV_16S);
  gx16_step_.resize(region_.height);
  gy16_step_.resize(region_.height);
  for (int i = 0; i < region_.height; ++i) {
    const float* ref = desired_.ptr<float>(region_.y + i) + region_.x;
    const float* gx = gx_.ptr<float>(i);
    const float* gy = gy_.ptr<float>(i);
    auto* r16 = ref16_.ptr<std::uint16_t>(i);
    auto* gx16 = gx16_.ptr<std::int16_t>(i);
    auto* gy16 = gy16_.ptr<std::int16_t>(i);
    const double sx = gx16_step_[i] = sixteenBitStep(gx, region_.width);
    const double sy = gy16_step_[i] = sixteenBitStep(gy, region_.width);
    for (int j = 0; j < region_.width; ++j) {
      r16[j] = static_cast<std::uint16_t>(std::lround(128.0 * ref[j]));
      gx16[j] = static_cast<std::int16_t>(std::lround(gx[j] / sx));
      gy16[j] = static_cast<std::int16_t>(std::lround(gy[j] / sy));
    }
  }
}

void PhotometricReference::sixteenBitBound(const cv::Mat& current, Eigen::Matrix<double, 6, 1>* Jte,
                                           double* squared_error) const {
  if (!sixteenBit()) throw Error("PhotometricReference::sixteenBitBound: no 16-bit pass");
  checkImage(current, "current");
  if (current.depth() != CV_8U || current.size() != desired_.size())
    throw Error("PhotometricReference::sixteenBitBound: expected an 8-bit frame of the desired image's size");
  constexpr double kDe = 1.0 / 256;  // half of the desired image's 1/128 step
  // w additions and three roundings per term (the float pass's c - ref, g e, then x).
  const double u = std::ldexp(1.0, -24), n = region_.width + 3.0, gamma = n * u / (1 - n * u);
  // Per basis function phi = [Ix, Ix x, Ix y, Iy, Iy x, Iy y]: the quantization's and the terms' sums.
  Eigen::Matrix<double, 6, 1> dq = Eigen::Matrix<double, 6, 1>::Zero(), mag = dq;
  double dee = 0, ee = 0;
  for (int i = 0; i < region_.height; ++i) {
    const float* ref = desired_.ptr<float>(region_.y + i) + region_.x;
    const unsigned char* c = current.ptr<unsigned char>(region_.y + i) + region_.x;
    const float* gx = gx_.ptr<float>(i);
    const float* gy = gy_.ptr<float>(i);
    const double dgx = 0.5 * gx16_step_[i], dgy = 0.5 * gy16_step_[i], ay = std::abs(ys_[i]);
    for (int j = 0; j < region_.width; ++j) {
      const double e = std::abs(static_cast<double>(c[j]) - ref[j]), ax = std::abs(xs_[j]);
      const double qx = dgx * e + std::abs(gx[j]) * kDe + dgx * kDe;
      const double qy = dgy * e + std::abs(gy[j]) * kDe + dgy * kDe;
      const double tx = std::abs(gx[j]) * e, ty = std::abs(gy[j]) * e;
      dq(0) += qx, dq(1) += qx * ax, dq(2) += qx * ay, dq(3) += qy, dq(4) += qy * ax, dq(5) += qy * ay;
      mag(0) += tx, mag(1) += tx * ax, mag(2) += tx * ay, mag(3) += ty, mag(4) += ty * ax, mag(5) += ty * ay;
      dee += 2 * e * kDe + kDe * kDe;
      ee += e * e;
    }
  }
  const Eigen::Matrix<double, 6, 6> C = parallelBasisToRows(plane_).cwiseAbs();
  // The 16-bit pass's terms are within the quantization of the float pass's: its rounding is on mag + dq.
  *Jte = C * (dq + gamma * (2 * mag + dq));
  *squared_error = dee + gamma * (2 * ee + dee);
}

// The smoothing of both images: a CV_32F or CV_8U image into a CV_32F *out (not in place), *tmp the row pass.
void PhotometricReference::smooth(const cv::Mat& image, cv::Mat* tmp, cv::Mat* out) const {
  separableSmooth(image, blur_kernel_.data(), static_cast<int>(blur_kernel_.size()), tmp, out);
}

const cv::Mat& PhotometricReference::prepare(const cv::Mat& current) const {
  checkImage(current, "current");
  if (current.size() != desired_.size())
    throw Error("photometric feature: the current image's size differs from the desired image's");
  if (options_.smoothing_sigma > 0) {
    smooth(current, &blur_rows_, &smoothed_);  // an 8-bit frame is widened in the row pass
    return smoothed_;
  }
  if (options_.gradient != GradientSource::kDesired && current.depth() != CV_32F) {
    current.convertTo(as_float_, CV_32F);
    return as_float_;
  }
  return current;
}

void PhotometricReference::accumulate(const cv::Mat& current, PhotometricNormalEquations* out) const {
  if (empty()) throw Error("PhotometricReference::accumulate: no desired image");
  const cv::Mat& cur = prepare(current);
  if (camera_.kind == CameraModelKind::kPerspective) {
    accumulatePerspective(cur, out);
  } else if (options_.gradient == GradientSource::kDesired) {
    accumulateDesiredGradient(cur, out);
  } else {
    accumulateParallelGeneric(cur, out);
  }
}

// The hot path: J^T J is the desired one; only e = I - I* and its moments with the desired gradient.
void PhotometricReference::accumulateDesiredGradient(const cv::Mat& cur,
                                                     PhotometricNormalEquations* out) const {
  ImageMoments m;
  const bool u8 = cur.depth() == CV_8U;
  const int w = region_.width;
  const double* xs = xs_.data();
  for (int i = 0; i < region_.height; ++i) {
    const float* ref = desired_.ptr<float>(region_.y + i) + region_.x;
    const float* gx = gx_.ptr<float>(i);
    const float* gy = gy_.ptr<float>(i);
    const unsigned char* mk = mask_.empty() ? nullptr : mask_.ptr<unsigned char>(i);
    RowMoments r;
    double ex0 = 0, ex1 = 0, ey0 = 0, ey1 = 0, ee = 0;
    long n = 0;
    if (u8) {
      const unsigned char* c = cur.ptr<unsigned char>(region_.y + i) + region_.x;
      if (!mk) {
        // The hot loop: single precision per row (four SSE lanes of ~250 terms each; 1e-6 relative), the
        // rows summed in double. omp simd lets the compiler reassociate the sums.
        float sums[5];
        if (sixteenBit()) {
          rowMoments16(c, ref16_.ptr<std::uint16_t>(i), gx16_.ptr<std::int16_t>(i),
                       gy16_.ptr<std::int16_t>(i), xs_f_.data(), w, sums);
          const double sx = gx16_step_[i] / 128, sy = gy16_step_[i] / 128;
          ex0 = sums[0] * sx, ex1 = sums[1] * xs_scale_ * sx, ey0 = sums[2] * sy,
          ey1 = sums[3] * xs_scale_ * sy;
          ee = sums[4] * (1.0 / (128 * 128));
        } else {
          rowMoments(c, ref, gx, gy, xs_f_.data(), w, sums);
          ex0 = sums[0], ex1 = sums[1] * xs_scale_, ey0 = sums[2], ey1 = sums[3] * xs_scale_, ee = sums[4];
        }
        n = w;
      } else {
        for (int j = 0; j < w; ++j) {
          if (!mk[j]) continue;
          const double e = static_cast<double>(c[j]) - ref[j];
          const double a = gx[j] * e, b = gy[j] * e;
          ex0 += a, ex1 += a * xs[j], ey0 += b, ey1 += b * xs[j], ee += e * e;
          ++n;
        }
      }
    } else {
      const float* c = cur.ptr<float>(region_.y + i) + region_.x;
      for (int j = 0; j < w; ++j) {
        if (mk && !mk[j]) continue;
        const double e = static_cast<double>(c[j]) - ref[j];
        const double a = gx[j] * e, b = gy[j] * e;
        ex0 += a, ex1 += a * xs[j], ey0 += b, ey1 += b * xs[j], ee += e * e;
        ++n;
      }
    }
    r.ex0 = ex0, r.ex1 = ex1, r.ey0 = ey0, r.ey1 = ey1, r.ee = ee, r.n = n;
    m.addRow(r, ys_[i], false);
  }
  out->JtJ = desired_JtJ_;
  m.finish(plane_, false, out);
}

// Parallel rows with the current or mean gradient (or the desired one, to build desired_JtJ_).
void PhotometricReference::accumulateParallelGeneric(const cv::Mat& cur,
                                                     PhotometricNormalEquations* out) const {
  ImageMoments m;
  const int w = region_.width;
  const auto stride = static_cast<std::ptrdiff_t>(cur.step1());
  const GradientSource src = options_.gradient;
  for (int i = 0; i < region_.height; ++i) {
    const float* ref = desired_.ptr<float>(region_.y + i) + region_.x;
    const float* c = cur.ptr<float>(region_.y + i) + region_.x;
    const float* dgx = gx_.ptr<float>(i);
    const float* dgy = gy_.ptr<float>(i);
    const unsigned char* mk = mask_.empty() ? nullptr : mask_.ptr<unsigned char>(i);
    RowMoments r;
    const float px = static_cast<float>(camera_.px), py = static_cast<float>(camera_.py);
    if (!mk) {
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
      FloatRowMoments f;
      // A row whose float sums overflow (grey levels per metre squared beyond 3e38: pixel scales near
      // 1e17 per metre, or huge float images) is summed again in double below.
      if (src != GradientSource::kDesired && hasAvx2Fma() &&
          (rowMomentsGradientAvx2(c, ref, dgx, dgy, xs_f_.data(), w, stride, px, py,
                                  src == GradientSource::kMean, row_gx_f_.data(), row_gy_f_.data(), &f),
           f.finite())) {
        const double s = xs_scale_, s2 = s * s;
        r.xx0 = f.xx0, r.xx1 = f.xx1 * s, r.xx2 = f.xx2 * s2, r.xy0 = f.xy0, r.xy1 = f.xy1 * s;
        r.xy2 = f.xy2 * s2, r.yy0 = f.yy0, r.yy1 = f.yy1 * s, r.yy2 = f.yy2 * s2;
        r.ex0 = f.ex0, r.ex1 = f.ex1 * s, r.ey0 = f.ey0, r.ey1 = f.ey1 * s, r.ee = f.ee, r.n = w;
        m.addRow(r, ys_[i], true);
        continue;
      }
#endif
      rowMomentsWithGradient(c, ref, dgx, dgy, xs_.data(), w, stride, px, py, src, row_gx_.data(),
                             row_gy_.data(), &r);
      m.addRow(r, ys_[i], true);
      continue;
    }
    for (int j = 0; j < w; ++j) {
      if (!mk[j]) continue;
      double gxv, gyv;
      if (src == GradientSource::kDesired) {
        gxv = dgx[j], gyv = dgy[j];
      } else {
        const float cgx = px * derivativeF(c + j, 1), cgy = py * derivativeF(c + j, stride);
        if (src == GradientSource::kCurrent) {
          gxv = cgx, gyv = cgy;
        } else {
          gxv = 0.5 * (cgx + dgx[j]), gyv = 0.5 * (cgy + dgy[j]);
        }
      }
      const double x = xs_[j], x2 = x * x;
      const double e = static_cast<double>(c[j]) - ref[j];
      const double xx = gxv * gxv, xy = gxv * gyv, yy = gyv * gyv;
      r.xx0 += xx, r.xx1 += xx * x, r.xx2 += xx * x2;
      r.xy0 += xy, r.xy1 += xy * x, r.xy2 += xy * x2;
      r.yy0 += yy, r.yy1 += yy * x, r.yy2 += yy * x2;
      const double a = gxv * e, b = gyv * e;
      r.ex0 += a, r.ex1 += a * x, r.ey0 += b, r.ey1 += b * x, r.ee += e * e;
      ++r.n;
    }
    m.addRow(r, ys_[i], true);
  }
  m.finish(plane_, true, out);
}

void PhotometricReference::accumulatePerspective(const cv::Mat& cur, PhotometricNormalEquations* out) const {
  // No moment trick here (the rows are not affine in a small basis): per-pixel rank-one updates of the
  // upper triangle. Used at low magnification only.
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
  double ee = 0;
  long n = 0;
  const auto stride = static_cast<std::ptrdiff_t>(cur.step1());
  const bool u8 = cur.depth() == CV_8U;
  for (int i = 0; i < region_.height; ++i) {
    const float* ref = desired_.ptr<float>(region_.y + i) + region_.x;
    const unsigned char* mk = mask_.empty() ? nullptr : mask_.ptr<unsigned char>(i);
    const double y = ys_[i];
    for (int j = 0; j < region_.width; ++j) {
      if (mk && !mk[j]) continue;
      const int col = region_.x + j, row = region_.y + i;
      double Ix, Iy;
      const double cI = u8 ? cur.ptr<unsigned char>(row)[col] : cur.ptr<float>(row)[col];
      if (options_.gradient == GradientSource::kDesired) {
        Ix = gx_.ptr<float>(i)[j], Iy = gy_.ptr<float>(i)[j];
      } else {
        double cx, cy;
        if (u8) {
          cx = derivativeAlongRow(cur.ptr<unsigned char>(row) + col);
          cy = derivativeAlongColumn(cur.ptr<unsigned char>(row) + col, stride);
        } else {
          cx = derivativeAlongRow(cur.ptr<float>(row) + col);
          cy = derivativeAlongColumn(cur.ptr<float>(row) + col, stride);
        }
        cx *= camera_.px, cy *= camera_.py;
        if (options_.gradient == GradientSource::kCurrent) {
          Ix = cx, Iy = cy;
        } else {
          Ix = 0.5 * (cx + gx_.ptr<float>(i)[j]), Iy = 0.5 * (cy + gy_.ptr<float>(i)[j]);
        }
      }
      const double x = xs_[j];
      const double Zinv = plane_.a + plane_.b * x + plane_.c * y;
      Eigen::Matrix<double, 6, 1> L;
      L << Ix * Zinv, Iy * Zinv, -(x * Ix + y * Iy) * Zinv, -Ix * x * y - (1 + y * y) * Iy,
          (1 + x * x) * Ix + Iy * x * y, Iy * x - Ix * y;
      const double e = cI - ref[j];
      H.selfadjointView<Eigen::Upper>().rankUpdate(L);
      g += L * e;
      ee += e * e;
      ++n;
    }
  }
  out->JtJ = H.selfadjointView<Eigen::Upper>();
  out->Jte = g;
  out->squared_error = ee;
  out->count = n;
}

void PhotometricReference::interaction(const cv::Mat& current, vpMatrix* L, vpColVector* e) const {
  if (empty()) throw Error("PhotometricReference::interaction: no desired image");
  checkImage(current, "current");
  if (current.size() != desired_.size())
    throw Error("photometric feature: the current image's size differs from the desired image's");
  cv::Mat cur;
  current.convertTo(cur, CV_32F);
  if (options_.smoothing_sigma > 0) {
    cv::Mat rows, smoothed;
    smooth(cur, &rows, &smoothed);
    cur = smoothed;
  }
  long n = 0;
  for (int i = 0; i < region_.height; ++i)
    for (int j = 0; j < region_.width; ++j)
      if (mask_.empty() || mask_.at<unsigned char>(i, j)) ++n;
  L->resize(static_cast<unsigned>(n), 6, false);
  e->resize(static_cast<unsigned>(n), false);
  unsigned k = 0;
  for (int i = 0; i < region_.height; ++i) {
    const int row = region_.y + i;
    const double y = ys_[i];
    for (int j = 0; j < region_.width; ++j) {
      if (!mask_.empty() && !mask_.at<unsigned char>(i, j)) continue;
      const int col = region_.x + j;
      // Gradients in double from the images themselves, exactly as ViSP computes them.
      const double dx = camera_.px * derivativeX(desired_, row, col);
      const double dy = camera_.py * derivativeY(desired_, row, col);
      const double cx = camera_.px * derivativeX(cur, row, col);
      const double cy = camera_.py * derivativeY(cur, row, col);
      double Ix = dx, Iy = dy;
      if (options_.gradient == GradientSource::kCurrent) Ix = cx, Iy = cy;
      if (options_.gradient == GradientSource::kMean) Ix = 0.5 * (cx + dx), Iy = 0.5 * (cy + dy);
      const double x = xs_[j];
      double* r = (*L)[k];
      if (camera_.kind == CameraModelKind::kParallel) {
        const double Z = plane_.a + plane_.b * x + plane_.c * y;
        r[0] = Ix, r[1] = Iy, r[2] = 0, r[3] = -Iy * Z, r[4] = Ix * Z, r[5] = Iy * x - Ix * y;
      } else {
        const double Zinv = plane_.a + plane_.b * x + plane_.c * y;
        r[0] = Ix * Zinv;
        r[1] = Iy * Zinv;
        r[2] = -(x * Ix + y * Iy) * Zinv;
        r[3] = -Ix * x * y - (1 + y * y) * Iy;
        r[4] = (1 + x * x) * Ix + Iy * x * y;
        r[5] = Iy * x - Ix * y;
      }
      (*e)[k] = static_cast<double>(cur.at<float>(row, col)) - desired_.at<float>(row, col);
      ++k;
    }
  }
}

}  // namespace semvs
