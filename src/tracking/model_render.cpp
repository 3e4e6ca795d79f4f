#include "semvs/tracking/model_render.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

namespace semvs {

void ModelRenderOptions::validate() const {
  const auto check = [](bool ok, const char* name, const char* expected) {
    if (!ok) throw Error(std::string("model render option ") + name + ": expected " + expected);
  };
  check(width >= 1 && width <= 8192 && height >= 1 && height <= 8192, "width/height",
        "sizes in [1, 8192] px");
  check(supersampling >= 1 && supersampling <= 8, "supersampling", "an integer in [1, 8]");
  const auto grey = [](double g) { return std::isfinite(g) && g >= 0 && g <= 255; };
  check(grey(background) && grey(face_dark) && grey(face_bright), "background/face_dark/face_bright",
        "grey levels in [0, 255]");
  check(std::isfinite(blur_sigma_px) && blur_sigma_px >= 0 && blur_sigma_px <= 20, "blur_sigma_px",
        "a sigma in [0, 20] px");
  check(std::isfinite(noise_sigma) && noise_sigma >= 0 && noise_sigma <= 100, "noise_sigma",
        "a sigma in [0, 100] grey levels");
}

cv::Mat renderModel(const CaoModel& model, const TrackingCamera& camera, const vpHomogeneousMatrix& wMo,
                    const ModelRenderOptions& o) {
  o.validate();
  const vpHomogeneousMatrix cMo = camera.cMw * wMo;
  const bool perspective = std::holds_alternative<PerspectiveProjection>(camera.model);
  std::vector<Eigen::Vector3d> cP;
  for (const auto& p : model.points) {
    const vpColVector c = cMo * vpColVector({p.x(), p.y(), p.z(), 1.0});
    cP.emplace_back(c[0], c[1], c[2]);
  }
  const Eigen::Matrix3d R =
      Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(cMo.getRotationMatrix().data);

  struct Visible {
    double depth;
    double grey;
    std::vector<Eigen::Vector2d> polygon;  // in sub-pixels
  };
  std::vector<Visible> faces;
  const int S = o.supersampling;
  for (int f = 0; f < static_cast<int>(model.faces.size()); ++f) {
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    bool front = true;
    for (int p : model.faces[f]) {
      centroid += cP[p];
      front = front && (!perspective || cP[p].z() > 0);
    }
    centroid /= static_cast<double>(model.faces[f].size());
    const Eigen::Vector3d n = R * model.faceNormal(f);
    const Eigen::Vector3d to_camera =
        perspective ? Eigen::Vector3d(-centroid.normalized()) : Eigen::Vector3d(0, 0, -1);
    const double c = n.dot(to_camera);
    if (!front || c <= 0) continue;
    Visible v{centroid.z(), o.face_dark + (o.face_bright - o.face_dark) * c, {}};
    for (int p : model.faces[f]) {
      // Pixel (u, v) of the output covers sub-pixels S u .. S u + S - 1, whose centre is at S u + (S - 1)
      // / 2.
      v.polygon.push_back(S * projectPoint(camera.model, cP[p]) + Eigen::Vector2d::Constant(0.5 * (S - 1)));
    }
    faces.push_back(std::move(v));
  }
  std::sort(faces.begin(), faces.end(), [](const Visible& a, const Visible& b) { return a.depth > b.depth; });

  // Scanline fill with exact centre sampling (even-odd rule): a sub-pixel is the face's when its centre is
  // inside the polygon, so an edge lands where the model puts it. cv::fillPoly also fills the pixels on the
  // boundary, which moves the right and bottom edges out by one sub-pixel.
  cv::Mat fine(o.height * S, o.width * S, CV_32FC1, cv::Scalar(o.background));
  std::vector<double> crossings;
  for (const auto& v : faces) {
    double y_min = 1e300, y_max = -1e300;
    for (const auto& p : v.polygon) {
      y_min = std::min(y_min, p.y());
      y_max = std::max(y_max, p.y());
    }
    const int r0 = std::max(0, static_cast<int>(std::ceil(y_min)));
    const int r1 = std::min(fine.rows - 1, static_cast<int>(std::floor(y_max)));
    for (int r = r0; r <= r1; ++r) {
      crossings.clear();
      for (std::size_t i = 0, j = v.polygon.size() - 1; i < v.polygon.size(); j = i++) {
        const auto& a = v.polygon[i];
        const auto& b = v.polygon[j];
        if ((a.y() > r) != (b.y() > r))
          crossings.push_back(a.x() + (r - a.y()) * (b.x() - a.x()) / (b.y() - a.y()));
      }
      std::sort(crossings.begin(), crossings.end());
      float* row = fine.ptr<float>(r);
      for (std::size_t k = 0; k + 1 < crossings.size(); k += 2) {
        const int c0 = std::max(0, static_cast<int>(std::ceil(crossings[k])));
        const int c1 = std::min(fine.cols - 1, static_cast<int>(std::ceil(crossings[k + 1])) - 1);
        for (int c = c0; c <= c1; ++c) row[c] = static_cast<float>(v.grey);
      }
    }
  }
  cv::Mat image;
  if (S > 1) {
    cv::resize(fine, image, cv::Size(o.width, o.height), 0, 0, cv::INTER_AREA);
  } else {
    image = fine;
  }
  if (o.blur_sigma_px > 0) cv::GaussianBlur(image, image, cv::Size(), o.blur_sigma_px);
  if (o.noise_sigma > 0) {
    cv::Mat noise(image.size(), CV_32FC1);
    cv::RNG rng(o.seed);
    rng.fill(noise, cv::RNG::NORMAL, 0, o.noise_sigma);
    image += noise;
  }
  cv::Mat out;
  image.convertTo(out, CV_8UC1);  // rounds and saturates
  return out;
}

}  // namespace semvs
