#include "semvs/features/photometric_feature.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>

namespace semvs {

namespace {

// A CV_32F reference binned `level` times with cv::pyrDown (as the current frames are).
cv::Mat referenceLevel(const cv::Mat& image, int level) {
  cv::Mat f;
  image.convertTo(f, CV_32F);
  for (int l = 0; l < level; ++l) {
    cv::Mat d;
    cv::pyrDown(f, d);
    f = d;
  }
  return f;
}

}  // namespace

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
    // pyrDown into the kept buffer: OpenCV reuses it when the size and type match.
    cv::Mat& dst = pyramid_[static_cast<std::size_t>(l)];
    if (dst.data == frame.data) dst = cv::Mat();
    cv::pyrDown(pyramid_[static_cast<std::size_t>(l - 1)], dst);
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
