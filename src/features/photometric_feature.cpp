#include "semvs/features/photometric_feature.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cstddef>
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
  if (image.depth() == CV_8U)
    pyramidDown<unsigned char>(image, &rows_u8_, out);
  else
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
