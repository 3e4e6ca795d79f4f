#include "semvs/tracking/model_render.hpp"

#include "semvs/core/status.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

namespace semvs {
namespace {

void checkOption(bool ok, const char* who, const char* name, const char* expected) {
  if (!ok) throw Error(std::string(who) + " option " + name + ": expected " + expected);
}

bool isGrey(double g) {
  return std::isfinite(g) && g >= 0 && g <= 255;
}

// A face that faces the camera, in the camera frame.
struct VisibleFace {
  int face = -1;
  double depth = 0;                      // of its centroid
  double cos_incidence = 0;              // between its outward normal and the direction to the camera
  Eigen::Vector3d normal;                // unit, camera frame
  double plane_d = 0;                    // normal . cX on the face
  std::vector<Eigen::Vector2d> polygon;  // in sub-pixels
};

struct Raster {
  std::vector<VisibleFace> faces;  // back to front
  cv::Mat label;                   // CV_32S at the sub-pixel resolution: index into faces, -1 background
  double far_depth = 0;            // the deepest point of the model, camera frame
};

// The faces that face the camera, filled back to front (painter's order) at S sub-pixels per pixel with
// exact centre sampling (even-odd rule): a sub-pixel is the face's when its centre is inside the polygon, so
// an edge lands where the model puts it. cv::fillPoly also fills the pixels on the boundary, which moves the
// right and bottom edges out by one sub-pixel.
Raster rasterize(const CaoModel& model, const TrackingCamera& camera, const vpHomogeneousMatrix& wMo,
                 int width, int height, int S) {
  const vpHomogeneousMatrix cMo = camera.cMw * wMo;
  const bool perspective = std::holds_alternative<PerspectiveProjection>(camera.model);
  Raster out;
  std::vector<Eigen::Vector3d> cP;
  out.far_depth = -1e300;
  for (const auto& p : model.points) {
    const vpColVector c = cMo * vpColVector({p.x(), p.y(), p.z(), 1.0});
    cP.emplace_back(c[0], c[1], c[2]);
    out.far_depth = std::max(out.far_depth, c[2]);
  }
  const Eigen::Matrix3d R =
      Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(cMo.getRotationMatrix().data);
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
    VisibleFace v{f, centroid.z(), c, n, n.dot(cP[model.faces[f][0]]), {}};
    for (int p : model.faces[f]) {
      // Pixel (u, v) of the output covers sub-pixels S u .. S u + S - 1, whose centre is at S u + (S - 1)
      // / 2.
      v.polygon.push_back(S * projectPoint(camera.model, cP[p]) + Eigen::Vector2d::Constant(0.5 * (S - 1)));
    }
    out.faces.push_back(std::move(v));
  }
  std::sort(out.faces.begin(), out.faces.end(),
            [](const VisibleFace& a, const VisibleFace& b) { return a.depth > b.depth; });

  out.label = cv::Mat(height * S, width * S, CV_32SC1, cv::Scalar(-1));
  std::vector<double> crossings;
  for (int i = 0; i < static_cast<int>(out.faces.size()); ++i) {
    const auto& polygon = out.faces[i].polygon;
    double y_min = 1e300, y_max = -1e300;
    for (const auto& p : polygon) {
      y_min = std::min(y_min, p.y());
      y_max = std::max(y_max, p.y());
    }
    const int r0 = std::max(0, static_cast<int>(std::ceil(y_min)));
    const int r1 = std::min(out.label.rows - 1, static_cast<int>(std::floor(y_max)));
    for (int r = r0; r <= r1; ++r) {
      crossings.clear();
      for (std::size_t a = 0, b = polygon.size() - 1; a < polygon.size(); b = a++) {
        const auto& pa = polygon[a];
        const auto& pb = polygon[b];
        if ((pa.y() > r) != (pb.y() > r))
          crossings.push_back(pa.x() + (r - pa.y()) * (pb.x() - pa.x()) / (pb.y() - pa.y()));
      }
      std::sort(crossings.begin(), crossings.end());
      int* row = out.label.ptr<int>(r);
      for (std::size_t k = 0; k + 1 < crossings.size(); k += 2) {
        const int c0 = std::max(0, static_cast<int>(std::ceil(crossings[k])));
        const int c1 = std::min(out.label.cols - 1, static_cast<int>(std::ceil(crossings[k + 1])) - 1);
        std::fill(row + std::max(c0, 0), row + std::max(c1 + 1, c0), i);
      }
    }
  }
  return out;
}

// The sub-pixel image averaged down to the output resolution.
cv::Mat downsample(const cv::Mat& fine, int width, int height) {
  if (fine.cols == width && fine.rows == height) return fine;
  cv::Mat image;
  cv::resize(fine, image, cv::Size(width, height), 0, 0, cv::INTER_AREA);
  return image;
}

// Depth cZ of the surface at each output pixel (the face that owns the pixel's central sub-pixel, else the
// substrate) and the metres per pixel there, for the defocus.
void surfaceDepth(const Raster& raster, const TrackingCamera& camera, int S, cv::Mat* depth,
                  cv::Mat* pixel_m) {
  const int height = raster.label.rows / S, width = raster.label.cols / S;
  *depth = cv::Mat(height, width, CV_64FC1);
  *pixel_m = cv::Mat(height, width, CV_64FC1);
  const auto* perspective = std::get_if<PerspectiveProjection>(&camera.model);
  const auto* parallel = std::get_if<ParallelProjection>(&camera.model);
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const int i = raster.label.at<int>(S * v + S / 2, S * u + S / 2);
      const Eigen::Vector2d uv(u, v);
      double z = raster.far_depth;
      if (i >= 0) {
        const VisibleFace& f = raster.faces[i];
        if (perspective != nullptr) {
          const Eigen::Vector2d x = perspective->backProject(uv);
          const double den = f.normal.dot(Eigen::Vector3d(x.x(), x.y(), 1));
          if (std::abs(den) > 1e-12) z = f.plane_d / den;
        } else if (std::abs(f.normal.z()) > 1e-12) {
          const Eigen::Vector2d x = parallel->backProject(uv);
          z = (f.plane_d - f.normal.x() * x.x() - f.normal.y() * x.y()) / f.normal.z();
        }
      }
      depth->at<double>(v, u) = z;
      pixel_m->at<double>(v, u) = perspective != nullptr
                                      ? std::abs(z) / (0.5 * (perspective->px() + perspective->py()))
                                      : 2 / (parallel->px() + parallel->py());
    }
  }
}

// Space-variant Gaussian blur: the image blurred at a ladder of sigmas (steps of at most 0.25 px or 15 %),
// each pixel interpolated linearly in sigma between the two rungs that bracket its own.
cv::Mat variableBlur(const cv::Mat& image, const cv::Mat& sigma) {
  double lo = 0, hi = 0;
  cv::minMaxLoc(sigma, &lo, &hi);
  std::vector<double> rungs{lo};
  while (rungs.back() < hi) rungs.push_back(std::min(hi, rungs.back() + std::max(0.25, 0.15 * rungs.back())));
  std::vector<cv::Mat> blurred;
  for (double s : rungs) {
    cv::Mat b;
    if (s > 0.05) {
      cv::GaussianBlur(image, b, cv::Size(), s, s, cv::BORDER_REFLECT);
    } else {
      b = image;
    }
    blurred.push_back(b);
  }
  if (rungs.size() == 1) return blurred[0];
  cv::Mat out(image.size(), CV_32FC1);
  for (int v = 0; v < image.rows; ++v) {
    const double* sv = sigma.ptr<double>(v);
    float* ov = out.ptr<float>(v);
    for (int u = 0; u < image.cols; ++u) {
      const double s = sv[u];
      const auto it = std::upper_bound(rungs.begin(), rungs.end(), s);
      const std::size_t k =
          std::min<std::size_t>(std::max<std::ptrdiff_t>(it - rungs.begin(), 1), rungs.size() - 1);
      const double t = std::clamp((s - rungs[k - 1]) / (rungs[k] - rungs[k - 1]), 0.0, 1.0);
      ov[u] = static_cast<float>((1 - t) * blurred[k - 1].ptr<float>(v)[u] + t * blurred[k].ptr<float>(v)[u]);
    }
  }
  return out;
}

}  // namespace

void ModelRenderOptions::validate() const {
  const char* who = "model render";
  checkOption(width >= 1 && width <= 8192 && height >= 1 && height <= 8192, who, "width/height",
              "sizes in [1, 8192] px");
  checkOption(supersampling >= 1 && supersampling <= 8, who, "supersampling", "an integer in [1, 8]");
  checkOption(isGrey(background) && isGrey(face_dark) && isGrey(face_bright), who,
              "background/face_dark/face_bright", "grey levels in [0, 255]");
  checkOption(std::isfinite(blur_sigma_px) && blur_sigma_px >= 0 && blur_sigma_px <= 20, who, "blur_sigma_px",
              "a sigma in [0, 20] px");
  checkOption(std::isfinite(noise_sigma) && noise_sigma >= 0 && noise_sigma <= 100, who, "noise_sigma",
              "a sigma in [0, 100] grey levels");
}

void SemRenderOptions::validate() const {
  const char* who = "SEM render";
  checkOption(width >= 1 && width <= 8192 && height >= 1 && height <= 8192, who, "width/height",
              "sizes in [1, 8192] px");
  checkOption(supersampling >= 1 && supersampling <= 8, who, "supersampling", "an integer in [1, 8]");
  checkOption(isGrey(background) && isGrey(face_grey), who, "background/face_grey",
              "grey levels in [0, 255]");
  checkOption(std::isfinite(max_tilt_gain) && max_tilt_gain >= 1 && max_tilt_gain <= 100, who,
              "max_tilt_gain", "a gain in [1, 100]");
  checkOption(isGrey(edge_brightening), who, "edge_brightening", "grey levels in [0, 255]");
  checkOption(std::isfinite(edge_width_px) && edge_width_px > 0 && edge_width_px <= 100, who, "edge_width_px",
              "a width in (0, 100] px");
  checkOption(std::isfinite(focus_depth_m), who, "focus_depth_m", "a finite depth in metres");
  try {
    beam.validate();
  } catch (const Error& e) {
    throw Error(std::string("SEM render option beam: ") + e.what());
  }
}

cv::Mat renderModel(const CaoModel& model, const TrackingCamera& camera, const vpHomogeneousMatrix& wMo,
                    const ModelRenderOptions& o) {
  o.validate();
  const int S = o.supersampling;
  const Raster raster = rasterize(model, camera, wMo, o.width, o.height, S);
  std::vector<float> grey;
  for (const auto& f : raster.faces) {
    grey.push_back(static_cast<float>(o.face_dark + (o.face_bright - o.face_dark) * f.cos_incidence));
  }
  cv::Mat fine(raster.label.size(), CV_32FC1);
  for (int r = 0; r < fine.rows; ++r) {
    const int* label = raster.label.ptr<int>(r);
    float* row = fine.ptr<float>(r);
    for (int c = 0; c < fine.cols; ++c)
      row[c] = label[c] < 0 ? static_cast<float>(o.background) : grey[label[c]];
  }
  cv::Mat image = downsample(fine, o.width, o.height);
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

cv::Mat renderModelSem(const CaoModel& model, const TrackingCamera& camera, const vpHomogeneousMatrix& wMo,
                       const SemRenderOptions& o) {
  o.validate();
  const int S = o.supersampling;
  const Raster raster = rasterize(model, camera, wMo, o.width, o.height, S);
  // Secant law: the beam enters a tilted face over a longer path near the surface, so more secondary
  // electrons escape.
  std::vector<float> grey;
  for (const auto& f : raster.faces) {
    grey.push_back(static_cast<float>(o.face_grey * std::min(1 / f.cos_incidence, o.max_tilt_gain)));
  }
  // Distance of every sub-pixel to the nearest boundary between two labels (a silhouette or an edge
  // between two faces): electrons escape through both surfaces there.
  // Only the part's bounding box (and a margin) can hold an edge: the rest is substrate.
  cv::Rect box;
  for (const auto& f : raster.faces) {
    for (const auto& p : f.polygon) {
      const cv::Rect px(static_cast<int>(std::floor(p.x())) - 2, static_cast<int>(std::floor(p.y())) - 2, 5,
                        5);
      box = box.empty() ? px : (box | px);
    }
  }
  box &= cv::Rect(0, 0, raster.label.cols, raster.label.rows);
  cv::Mat fine(raster.label.size(), CV_32FC1, cv::Scalar(o.background));
  const cv::Mat L = raster.label(box);
  cv::Mat not_edge(L.size(), CV_8UC1, cv::Scalar(255));
  for (int r = 0; r < L.rows; ++r) {
    const int* row = L.ptr<int>(r);
    const int* below = r + 1 < L.rows ? L.ptr<int>(r + 1) : row;
    unsigned char* out = not_edge.ptr<unsigned char>(r);
    unsigned char* out_below = r + 1 < L.rows ? not_edge.ptr<unsigned char>(r + 1) : out;
    for (int c = 0; c < L.cols; ++c) {
      if (c + 1 < L.cols && row[c + 1] != row[c]) out[c] = out[c + 1] = 0;
      if (below[c] != row[c]) out[c] = out_below[c] = 0;
    }
  }
  cv::Mat distance;
  cv::distanceTransform(not_edge, distance, cv::DIST_L2, cv::DIST_MASK_3);
  // exp(-d / width) tabulated every 1/16 sub-pixel up to 12 widths (below 1e-5 of the brightening beyond).
  const double width_sub = o.edge_width_px * S;
  std::vector<float> brightening(static_cast<std::size_t>(std::ceil(12 * width_sub * 16)) + 1);
  for (std::size_t k = 0; k < brightening.size(); ++k)
    brightening[k] = static_cast<float>(o.edge_brightening * std::exp(-(k / 16.0) / width_sub));
  for (int r = 0; r < L.rows; ++r) {
    const int* label = L.ptr<int>(r);
    const float* d = distance.ptr<float>(r);
    float* row = fine.ptr<float>(box.y + r) + box.x;
    for (int c = 0; c < L.cols; ++c) {
      if (label[c] < 0) {
        row[c] = static_cast<float>(o.background);
        continue;
      }
      const std::size_t k = static_cast<std::size_t>(d[c] * 16 + 0.5f);
      row[c] = grey[label[c]] + (k < brightening.size() ? brightening[k] : 0.0f);
    }
  }
  const cv::Mat image = downsample(fine, o.width, o.height);

  cv::Mat depth, pixel_m;
  surfaceDepth(raster, camera, S, &depth, &pixel_m);
  cv::Mat sigma(depth.size(), CV_64FC1);
  for (int v = 0; v < depth.rows; ++v) {
    const double* z = depth.ptr<double>(v);
    const double* p = pixel_m.ptr<double>(v);
    double* sv = sigma.ptr<double>(v);
    for (int u = 0; u < depth.cols; ++u)
      sv[u] = o.beam.diameter(o.focus_depth_m - z[u]) / kFwhmToSigma / p[u];
  }
  cv::Mat out = variableBlur(image, sigma);
  cv::min(cv::max(out, 0.0), 255.0, out);
  return out;
}

}  // namespace semvs
