#pragma once
// The synthetic CAD-tracking scene shared by the model tracker's tests and its benchmark (header only, so
// the benchmark includes it without linking the test support library): a box model, parallel cameras
// looking at the origin of w from a polar angle and an azimuth, and the flat-shaded images of the model in
// each view.

#include "semvs/tracking/cao_model.hpp"
#include "semvs/tracking/model_render.hpp"
#include "semvs/tracking/model_tracker.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>
#include <visp3/core/vpMath.h>

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

namespace semvs::test {

// A box of size (a, b, c) metres centred on the origin, faces counter-clockwise seen from outside.
inline CaoModel box(double a, double b, double c) {
  const double x = a / 2, y = b / 2, z = c / 2;
  std::string text = "V1\n8\n";
  for (int k = 0; k < 8; ++k) {
    text += std::to_string((k & 1) ? x : -x) + " " + std::to_string((k & 2) ? y : -y) + " " +
            std::to_string((k & 4) ? z : -z) + "\n";
  }
  text += "0\n0\n6\n4 0 2 3 1\n4 4 5 7 6\n4 0 1 5 4\n4 2 6 7 3\n4 0 4 6 2\n4 1 3 7 5\n0\n0\n";
  return parseCaoModel(text, "box.cao");
}

// The pose wMc of a camera looking at the origin of w from polar angle theta and azimuth phi, its x axis
// horizontal, `distance` metres back along its axis.
inline vpHomogeneousMatrix lookingAtOrigin(double theta_deg, double phi_deg, double distance) {
  const double th = vpMath::rad(theta_deg), ph = vpMath::rad(phi_deg);
  const Eigen::Vector3d z =
      -Eigen::Vector3d(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
  Eigen::Vector3d x = Eigen::Vector3d::UnitZ().cross(z);
  if (x.norm() < 1e-9) x = Eigen::Vector3d::UnitX();
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);
  vpHomogeneousMatrix wMc;
  for (int r = 0; r < 3; ++r) {
    wMc[r][0] = x[r];
    wMc[r][1] = y[r];
    wMc[r][2] = z[r];
    wMc[r][3] = -distance * z[r];
  }
  return wMc;
}

// A parallel (telecentric) camera of a 640 x 480 image looking at the origin of w, 10 mm back along its
// axis (depth only orders the faces).
inline TrackingCamera telecentric(double theta_deg, double phi_deg, double px_per_m) {
  return {ParallelProjection(px_per_m, px_per_m, 320, 240),
          lookingAtOrigin(theta_deg, phi_deg, 0.01).inverse()};
}

// The flat-shaded images of the model in every camera, with Gaussian noise of `noise` grey levels; view v's
// noise seed is seed * 7919 + v.
inline std::vector<cv::Mat> renderViews(const CaoModel& m, const std::vector<TrackingCamera>& cams,
                                        const vpHomogeneousMatrix& wMo, double noise, std::uint64_t seed) {
  std::vector<cv::Mat> images;
  for (std::size_t v = 0; v < cams.size(); ++v) {
    ModelRenderOptions o;
    o.noise_sigma = noise;
    o.seed = seed * 7919 + v;
    images.push_back(renderModel(m, cams[v], wMo, o));
  }
  return images;
}

}  // namespace semvs::test
