#include "semvs/features/photometric_feature.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/core.hpp>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#endif

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace semvs {

namespace {

// The binomial taps 1 4 6 4 1, summed as cv::pyrDown's scalar code sums them (its SIMD lanes group the
// float sums otherwise: equal within float rounding).
template <class A>
inline A binomial5(A m2, A m1, A c, A p1, A p2) {
  return c * 6 + (m1 + p1) * 4 + m2 + p2;
}

inline unsigned char scaleDown(int sum) {
  return static_cast<unsigned char>((sum + 128) >> 8);  // the weights sum to 256; half up, as OpenCV
}
inline float scaleDown(float sum) {
  return sum * (1.0f / 256);
}

// The row pass: out column x from image columns 2x - 2 .. 2x + 2, reflected (101) at both ends.
template <class T, class A>
void pyramidRows(const cv::Mat& image, int out_cols, A* rows) {
  const int w = image.cols;
  // Columns x in [1, inner_end) have all five taps inside the image.
  const int inner_end = std::max(1, std::min(out_cols, (w - 1) / 2));
  for (int i = 0; i < image.rows; ++i) {
    const T* s = image.ptr<T>(i);
    A* o = rows + static_cast<std::ptrdiff_t>(i) * out_cols;
    auto at = [&](int col) {
      return static_cast<A>(s[cv::borderInterpolate(col, w, cv::BORDER_REFLECT_101)]);
    };
    auto edge = [&](int x) {
      o[x] = binomial5(at(2 * x - 2), at(2 * x - 1), at(2 * x), at(2 * x + 1), at(2 * x + 2));
    };
    edge(0);
    for (int x = 1; x < inner_end; ++x) {
      const T* c = s + 2 * x;
      o[x] = binomial5<A>(c[-2], c[-1], c[0], c[1], c[2]);
    }
    for (int x = inner_end; x < out_cols; ++x) edge(x);
  }
}

// The column pass: out row y from the row pass's rows 2y - 2 .. 2y + 2, reflected (101).
template <class T, class A>
void pyramidColumns(const A* rows, int in_rows, cv::Mat* out) {
  const int w = out->cols;
  for (int y = 0; y < out->rows; ++y) {
    const A* r[5];
    for (int k = 0; k < 5; ++k)
      r[k] = rows + static_cast<std::ptrdiff_t>(
                        cv::borderInterpolate(2 * y - 2 + k, in_rows, cv::BORDER_REFLECT_101)) *
                        w;
    T* o = out->ptr<T>(y);
    for (int x = 0; x < w; ++x) o[x] = scaleDown(binomial5(r[0][x], r[1][x], r[2][x], r[3][x], r[4][x]));
  }
}

template <class T, class A>
void pyramidDown(const cv::Mat& image, std::vector<A>* rows, cv::Mat* out) {
  const int out_cols = (image.cols + 1) / 2, out_rows = (image.rows + 1) / 2, in_rows = image.rows;
  // resize keeps the capacity: a smaller level after a larger one reuses the buffer.
  rows->resize(static_cast<std::size_t>(in_rows) * static_cast<std::size_t>(out_cols));
  pyramidRows<T>(image, out_cols, rows->data());
  // *out is sized after the row pass, so that it may be the image itself.
  out->create(out_rows, out_cols, cv::DataType<T>::type);
  pyramidColumns<T>(rows->data(), in_rows, out);
}

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
// The byte path in AVX2, one output row at a time: the five input rows' sums first (at most 16 x 255: 16
// bits), split by column parity as they are loaded (the even bytes of a pair are its low byte), then the
// five columns' from the even and odd sums (at most 256 x 255: still 16 bits). The same integer sums as the
// row pass then the column pass, so the same bytes, without their 32-bit buffer of the whole image; the
// columns at the edges by the scalar formula with the reflected index.
inline unsigned verticalSum(const unsigned char* const* r, int col) {
  return r[0][col] + r[4][col] + 4u * (r[1][col] + r[3][col]) + 6u * r[2][col];
}
inline unsigned parityAt(const std::uint16_t* even, const std::uint16_t* odd, int col, int w) {
  col = cv::borderInterpolate(col, w, cv::BORDER_REFLECT_101);
  return col & 1 ? odd[col >> 1] : even[col >> 1];
}
// Pairs k .. k + 15 of the five rows' sums: columns 2k .. 2k + 31.
__attribute__((target("avx2"))) inline void verticalSumsAvx2(const unsigned char* const* r, int k,
                                                             std::uint16_t* even, std::uint16_t* odd) {
  const __m256i low = _mm256_set1_epi16(0x00ff), six = _mm256_set1_epi16(6);
  __m256i x[5];
  for (int i = 0; i < 5; ++i) x[i] = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(r[i] + 2 * k));
  const __m256i ev = _mm256_add_epi16(
      _mm256_add_epi16(_mm256_and_si256(x[0], low), _mm256_and_si256(x[4], low)),
      _mm256_add_epi16(
          _mm256_slli_epi16(_mm256_add_epi16(_mm256_and_si256(x[1], low), _mm256_and_si256(x[3], low)), 2),
          _mm256_mullo_epi16(_mm256_and_si256(x[2], low), six)));
  const __m256i od = _mm256_add_epi16(
      _mm256_add_epi16(_mm256_srli_epi16(x[0], 8), _mm256_srli_epi16(x[4], 8)),
      _mm256_add_epi16(
          _mm256_slli_epi16(_mm256_add_epi16(_mm256_srli_epi16(x[1], 8), _mm256_srli_epi16(x[3], 8)), 2),
          _mm256_mullo_epi16(_mm256_srli_epi16(x[2], 8), six)));
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(even + k), ev);
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(odd + k), od);
}
// Output columns x .. x + 15 from even[x - 1 .. x + 16] and odd[x - 1 .. x + 15].
__attribute__((target("avx2"))) inline void horizontalSumsAvx2(const std::uint16_t* even,
                                                               const std::uint16_t* odd, int x,
                                                               unsigned char* o) {
  const __m256i six = _mm256_set1_epi16(6), half = _mm256_set1_epi16(128);
  const auto* e = reinterpret_cast<const __m256i*>(even + x - 1);
  const auto* d = reinterpret_cast<const __m256i*>(odd + x - 1);
  const __m256i sum = _mm256_add_epi16(
      _mm256_add_epi16(_mm256_loadu_si256(e),
                       _mm256_loadu_si256(reinterpret_cast<const __m256i*>(even + x + 1))),
      _mm256_add_epi16(
          _mm256_slli_epi16(_mm256_add_epi16(_mm256_loadu_si256(d),
                                             _mm256_loadu_si256(reinterpret_cast<const __m256i*>(odd + x))),
                            2),
          _mm256_mullo_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(even + x)), six)));
  const __m256i q = _mm256_srli_epi16(_mm256_add_epi16(sum, half), 8);
  const __m256i bytes = _mm256_permute4x64_epi64(_mm256_packus_epi16(q, q), 0x08);
  _mm_storeu_si128(reinterpret_cast<__m128i*>(o + x), _mm256_castsi256_si128(bytes));
}
// At least 64 columns. The last vector of each pass overlaps the one before (the same values written
// twice) rather than leaving its columns to the scalar formula.
__attribute__((target("avx2"))) void pyramidDownBytesAvx2(const cv::Mat& image, std::uint16_t* even,
                                                          std::uint16_t* odd, cv::Mat* out) {
  const int w = image.cols, h = image.rows, ne = (w + 1) / 2, no = w / 2;
  for (int y = 0; y < out->rows; ++y) {
    const unsigned char* r[5];
    for (int k = 0; k < 5; ++k)
      r[k] = image.ptr<unsigned char>(cv::borderInterpolate(2 * y - 2 + k, h, cv::BORDER_REFLECT_101));
    int k = 0;
    for (; 2 * k + 32 <= w; k += 16) verticalSumsAvx2(r, k, even, odd);
    if (k < no) {  // pairs up to (w - 32) / 2 + 15 = no - 1
      verticalSumsAvx2(r, (w - 32) / 2, even, odd);
      k = no;
    }
    for (; k < ne; ++k) {  // an odd width's last column
      even[k] = static_cast<std::uint16_t>(verticalSum(r, 2 * k));
      if (k < no) odd[k] = static_cast<std::uint16_t>(verticalSum(r, 2 * k + 1));
    }
    unsigned char* o = out->ptr<unsigned char>(y);
    auto scalar = [&](int x) {  // no intrinsics: the target does not matter here
      const unsigned sum = parityAt(even, odd, 2 * x - 2, w) + parityAt(even, odd, 2 * x + 2, w) +
                           4 * (parityAt(even, odd, 2 * x - 1, w) + parityAt(even, odd, 2 * x + 1, w)) +
                           6 * parityAt(even, odd, 2 * x, w);
      o[x] = static_cast<unsigned char>((sum + 128) >> 8);
    };
    // Columns x in [1, inner_end) read even[x - 1 .. x + 1] and odd[x - 1 .. x] unreflected.
    const int inner_end = std::min(ne - 1, no);
    scalar(0);
    int x = 1;
    for (; x + 16 <= inner_end; x += 16) horizontalSumsAvx2(even, odd, x, o);
    if (x < inner_end) {
      horizontalSumsAvx2(even, odd, inner_end - 16, o);
      x = inner_end;
    }
    for (; x < out->cols; ++x) scalar(x);
  }
}
bool hasAvx2() {
  static const bool yes = (__builtin_cpu_init(), __builtin_cpu_supports("avx2"));
  return yes;
}
#endif

// A CV_32F reference binned `level` times by the code that bins the current frames.
cv::Mat referenceLevel(const cv::Mat& image, int level) {
  cv::Mat f;
  image.convertTo(f, CV_32F);
  PyramidDownsampler downsampler;
  for (int l = 0; l < level; ++l) downsampler.apply(f, &f);
  return f;
}

}  // namespace

void PyramidDownsampler::apply(const cv::Mat& image, cv::Mat* out) {
  if (!out || image.empty() || image.channels() != 1 || (image.depth() != CV_8U && image.depth() != CV_32F))
    throw Error("PyramidDownsampler: expected a CV_8U or CV_32F one-channel image and an output");
  if (image.depth() == CV_8U) {
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
    if (image.cols >= 64 && hasAvx2()) {
      const cv::Mat src = image;  // keeps the image's data while *out, which may be it, is resized
      const std::size_t ne = static_cast<std::size_t>(image.cols + 1) / 2;
      // Two halves of a row's sums, the odd one after the even one; resize keeps the capacity.
      parity_sums_.resize(2 * ne);
      out->create((src.rows + 1) / 2, (src.cols + 1) / 2, CV_8U);
      return pyramidDownBytesAvx2(src, parity_sums_.data(), parity_sums_.data() + ne, out);
    }
#endif
    pyramidDown<unsigned char>(image, &rows_u8_, out);
  } else
    pyramidDown<float>(image, &rows_f32_, out);
}

PhotometricPyramidFeature::PhotometricPyramidFeature(const cv::Mat& desired_plus,
                                                     const cv::Mat& desired_minus, const CameraModel& camera,
                                                     const DepthPlane& plane,
                                                     const std::vector<PhotometricLevel>& levels) {
  if (levels.empty()) throw Error("PhotometricPyramidFeature: needs at least one level");
  // The rows of the hybrid law's feature are the parallel ones (the SEM at servo magnifications).
  if (camera.kind != CameraModelKind::kParallel)
    throw Error("PhotometricPyramidFeature: the camera must be parallel, not " +
                std::string(toString(camera.kind)));
  // Checked on level 0, so that the message names the frames' size, not a coarse rung's.
  if (static_cast<unsigned>(desired_plus.cols) != camera.width ||
      static_cast<unsigned>(desired_plus.rows) != camera.height)
    throw Error("PhotometricPyramidFeature: the camera describes " + std::to_string(camera.width) + "x" +
                std::to_string(camera.height) + " images, the desired frames are " +
                std::to_string(desired_plus.cols) + "x" + std::to_string(desired_plus.rows));
  int depth = 1;
  for (const PhotometricLevel& l : levels) {
    PhotometricOptions po;
    po.gradient = l.gradient;
    po.smoothing_sigma = l.smoothing_sigma;
    po.border = std::max(4, 10 >> l.level);
    // The finest rung's pass (desired gradient) streams its references from memory: 16 bits halve that.
    po.sixteen_bit_desired = true;
    const CameraModel cam = camera.atLevel(l.level);
    Rung r;
    r.level = l;
    r.plus = PhotometricReference(referenceLevel(desired_plus, l.level), cam, plane, po);
    r.minus = PhotometricReference(referenceLevel(desired_minus, l.level), cam, plane, po);
    rungs_.push_back(std::move(r));
    depth = std::max(depth, l.level + 1);
  }
  pyramid_.assign(static_cast<std::size_t>(depth), cv::Mat());
}

const PhotometricReference& PhotometricPyramidFeature::reference(int rung, int parity) const {
  if (rung < 0 || rung >= rungs()) throw Error("PhotometricPyramidFeature: no rung " + std::to_string(rung));
  const Rung& r = rungs_[static_cast<std::size_t>(rung)];
  return parity > 0 ? r.plus : r.minus;
}

double PhotometricPyramidFeature::axisDepth(int rung, int parity) const {
  return reference(rung, parity).plane().a;
}

void PhotometricPyramidFeature::buildPyramid(const cv::Mat& frame, int levels) {
  if (static_cast<int>(pyramid_.size()) < levels) pyramid_.resize(static_cast<std::size_t>(levels));
  pyramid_[0] = frame;  // a header: no copy
  for (int l = 1; l < levels; ++l) {
    // Into the kept buffer, which create() reuses when the size and type match.
    cv::Mat& dst = pyramid_[static_cast<std::size_t>(l)];
    if (dst.data == frame.data) dst = cv::Mat();
    downsampler_.apply(pyramid_[static_cast<std::size_t>(l - 1)], &dst);
  }
}

void PhotometricPyramidFeature::compute(const cv::Mat& frame, int parity, int rung, FeatureEquations* out) {
  const PhotometricReference& ref = reference(rung, parity);
  const int level = rungs_[static_cast<std::size_t>(rung)].level.level;
  buildPyramid(frame, level + 1);
  ref.accumulate(pyramid_[static_cast<std::size_t>(level)], out);
  out->noise = out->rmsError();
}

}  // namespace semvs
