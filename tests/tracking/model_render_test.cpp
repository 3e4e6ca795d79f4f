// The SEM rendering of CAD parts (renderModelSem): options named when out of range, the secant law of the
// secondary-electron yield on tilted faces, the bright band along edges, defocus that follows each pixel's
// own depth, and the flat-shaded renderer unchanged by the shared rasterizer.
#include "semvs/tracking/model_render.hpp"

#include "model_scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

namespace semvs {
namespace {

constexpr double kPxPerM = 0.15e6;

const CaoModel& part() {
  static const CaoModel m = test::box(1.2e-3, 1.0e-3, 0.8e-3);
  return m;
}

float at(const cv::Mat& image, double u, double v) {
  return image.at<float>(static_cast<int>(std::lround(v)), static_cast<int>(std::lround(u)));
}

TEST(SemRenderOptions, DefaultsAreValidAndEachBadOptionIsNamedInOneLine) {
  EXPECT_NO_THROW(SemRenderOptions().validate());
  const auto message = [](auto set) {
    SemRenderOptions o;
    set(o);
    return test::errorOf([&] { o.validate(); });
  };
  EXPECT_EQ(message([](auto& o) { o.max_tilt_gain = 0.5; }),
            "SEM render option max_tilt_gain: expected a gain in [1, 100]");
  EXPECT_EQ(message([](auto& o) { o.edge_width_px = std::nan(""); }),
            "SEM render option edge_width_px: expected a width in (0, 100] px");
  EXPECT_EQ(message([](auto& o) { o.face_grey = 300; }),
            "SEM render option background/face_grey: expected grey levels in [0, 255]");
  EXPECT_EQ(message([](auto& o) { o.focus_depth_m = INFINITY; }),
            "SEM render option focus_depth_m: expected a finite depth in metres");
  EXPECT_EQ(message([](auto& o) { o.beam.alpha = -1; }).rfind("SEM render option beam: ", 0), 0u);
}

// Head-on, the top face has the yield of normal incidence; seen 60 deg off its normal, twice that (1 / cos
// 60 deg), and the side face seen 30 deg off its normal 1 / cos 30 deg.
TEST(RenderModelSem, TiltedFacesAreBrighterAsOneOverTheCosineOfTheIncidence) {
  SemRenderOptions o;
  o.edge_brightening = 0;
  const TrackingCamera top = test::telecentric(0, 0, kPxPerM);
  o.focus_depth_m = (top.cMw * vpHomogeneousMatrix())[2][3];
  const cv::Mat head_on = renderModelSem(part(), top, vpHomogeneousMatrix(), o);
  ASSERT_EQ(head_on.type(), CV_32FC1);
  EXPECT_NEAR(at(head_on, 320, 240), o.face_grey, 0.5);
  EXPECT_NEAR(at(head_on, 10, 10), o.background, 0.5);

  const TrackingCamera tilted = test::telecentric(60, 0, kPxPerM);
  o.focus_depth_m = (tilted.cMw * vpHomogeneousMatrix())[2][3];
  const cv::Mat image = renderModelSem(part(), tilted, vpHomogeneousMatrix(), o);
  const auto centre = [&](const Eigen::Vector3d& wX) {
    const vpColVector c = tilted.cMw * vpColVector({wX.x(), wX.y(), wX.z(), 1.0});
    return projectPoint(tilted.model, Eigen::Vector3d(c[0], c[1], c[2]));
  };
  const Eigen::Vector2d top_face = centre({0, 0, 0.4e-3}), side_face = centre({0.6e-3, 0, 0});
  EXPECT_NEAR(at(image, top_face.x(), top_face.y()), 2 * o.face_grey, 1.0);
  EXPECT_NEAR(at(image, side_face.x(), side_face.y()), o.face_grey / std::cos(vpMath::rad(30)), 1.0);
}

TEST(RenderModelSem, EdgesCarryABrightBandThatDecaysIntoTheFace) {
  SemRenderOptions o;
  const TrackingCamera top = test::telecentric(0, 0, kPxPerM);
  o.focus_depth_m = (top.cMw * vpHomogeneousMatrix())[2][3];
  const cv::Mat image = renderModelSem(part(), top, vpHomogeneousMatrix(), o);
  // The top face spans u = 320 -+ 90 px; its left edge at u = 230.
  const double near_edge = at(image, 231, 240), inside = at(image, 234, 240), centre = at(image, 320, 240);
  EXPECT_GT(near_edge, centre + 0.3 * o.edge_brightening);
  EXPECT_GT(near_edge, inside);
  EXPECT_GT(inside, centre + 1);
  EXPECT_NEAR(centre, o.face_grey, 0.5);
}

// Two 0.4 mm blocks seen head-on, their top faces 0.5 mm apart in depth, under a beam of wide aperture
// (alpha 0.02: sigma 1.3 px 0.5 mm out of focus). The block in focus has a sharp edge; the other's face
// is blurred into its edge. Moving the focus to the other block swaps them.
TEST(RenderModelSem, DefocusFollowsEachPixelsOwnDepth) {
  // Block A centred at x = -0.5 mm, top at z = 0.3 mm; block B at x = +0.5 mm, top at z = -0.2 mm.
  std::string cao = "V1\n16\n";
  const auto corners = [&](double cx, double top) {
    for (int k = 0; k < 8; ++k) {
      cao += std::to_string(cx + ((k & 1) ? 0.2e-3 : -0.2e-3)) + " " +
             std::to_string((k & 2) ? 0.2e-3 : -0.2e-3) + " " + std::to_string((k & 4) ? top : top - 0.1e-3) +
             "\n";
    }
  };
  corners(-0.5e-3, 0.3e-3);
  corners(0.5e-3, -0.2e-3);
  cao += "0\n0\n12\n";
  for (int b : {0, 8}) {
    for (const char* f : {"0 2 3 1", "4 5 7 6", "0 1 5 4", "2 6 7 3", "0 4 6 2", "1 3 7 5"}) {
      std::istringstream in(f);
      cao += "4";
      for (int i; in >> i;) cao += " " + std::to_string(i + b);
      cao += "\n";
    }
  }
  cao += "0\n0\n";
  const CaoModel blocks = parseCaoModel(cao, "blocks.cao");
  const TrackingCamera top = test::telecentric(0, 0, kPxPerM);
  SemRenderOptions o;
  o.edge_brightening = 0;
  o.beam.alpha = 0.02;
  // The camera looks down -z from z = 10 mm: depth 10 mm - z.
  const double depth_a = 0.01 - 0.3e-3, depth_b = 0.01 + 0.2e-3;
  // Left edges of the blocks' top faces: u = 320 + 150 (x - 0.2 mm) / mm.
  const int edge_a = 320 - 105, edge_b = 320 + 45;
  // How much of the face's grey the first 4 pixels inside its left edge lack: ~0 when sharp.
  const auto deficit = [&](const cv::Mat& image, int edge) {
    double d = 0;
    for (int k = 1; k <= 4; ++k) d += o.face_grey - image.at<float>(240, edge + k);
    return d;
  };
  o.focus_depth_m = depth_a;
  const cv::Mat focus_a = renderModelSem(blocks, top, vpHomogeneousMatrix(), o);
  o.focus_depth_m = depth_b;
  const cv::Mat focus_b = renderModelSem(blocks, top, vpHomogeneousMatrix(), o);
  const double a_in_a = deficit(focus_a, edge_a), b_in_a = deficit(focus_a, edge_b);
  const double a_in_b = deficit(focus_b, edge_a), b_in_b = deficit(focus_b, edge_b);
  std::printf("grey lacking inside the edge, focus on A: A %.1f, B %.1f; focus on B: A %.1f, B %.1f\n",
              a_in_a, b_in_a, a_in_b, b_in_b);
  EXPECT_LT(a_in_a, 1.0);
  EXPECT_LT(b_in_b, 1.0);
  // A step blurred by the beam's sigma 0.5 mm out of focus lacks (face - background) sum_k Q(k / sigma).
  const double sigma = o.beam.diameter(0.5e-3) / kFwhmToSigma * kPxPerM;
  double expected = 0;
  for (int k = 1; k <= 4; ++k)
    expected += (o.face_grey - o.background) * 0.5 * std::erfc(k / (sigma * std::sqrt(2.0)));
  std::printf("expected out of focus (sigma %.2f px): %.1f\n", sigma, expected);
  EXPECT_NEAR(b_in_a, expected, 0.2 * expected);
  EXPECT_NEAR(a_in_b, expected, 0.2 * expected);
  EXPECT_NEAR(focus_a.at<float>(240, 320 - 75), o.face_grey, 0.5);  // the middle of A's face
}

// The flat-shaded renderer, now on the shared rasterizer, keeps its exact edge placement: a frontal box's
// 180 px top face covers columns 230 .. 409 (the edge pixels at half coverage).
TEST(RenderModel, FlatShadedEdgesStayWhereTheModelPutsThem) {
  ModelRenderOptions o;
  o.blur_sigma_px = 0;
  const cv::Mat image = renderModel(part(), test::telecentric(0, 0, kPxPerM), vpHomogeneousMatrix(), o);
  EXPECT_EQ(image.at<unsigned char>(240, 228), o.background);
  EXPECT_EQ(image.at<unsigned char>(240, 231), o.face_bright);
  EXPECT_EQ(image.at<unsigned char>(240, 408), o.face_bright);
  EXPECT_EQ(image.at<unsigned char>(240, 411), o.background);
  const int edge = image.at<unsigned char>(240, 230);
  EXPECT_GT(edge, o.background);
  EXPECT_LT(edge, o.face_bright);
}

}  // namespace
}  // namespace semvs
