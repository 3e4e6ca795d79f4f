#include "semvs/control/coarse_registration.hpp"

#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <vector>

namespace semvs {

void CoarseRegistrationOptions::validate() const {
  if (level < 0 || level > 6) throw Error("CoarseRegistrationOptions.level: must be in [0, 6]");
  if (!(max_angle_deg >= 0 && max_angle_deg <= 45))
    throw Error("CoarseRegistrationOptions.max_angle_deg: must be in [0, 45]");
  if (!(angle_step_deg > 0)) throw Error("CoarseRegistrationOptions.angle_step_deg: must be positive");
  if (sidelobe_exclusion < 1 || sidelobe_exclusion > 64)
    throw Error("CoarseRegistrationOptions.sidelobe_exclusion: must be in [1, 64]");
}

cv::Mat pyramidLevel(const cv::Mat& image, int level) {
  cv::Mat f;
  image.convertTo(f, CV_32F);
  for (int l = 0; l < level; ++l) {
    cv::Mat d;
    cv::pyrDown(f, d);
    f = d;
  }
  return f;
}

void correlationPeakConfidence(const cv::Mat& surface, cv::Point peak, int exclusion,
                               double* peak_to_sidelobe, double* second_peak_ratio) {
  CV_Assert(surface.type() == CV_32F && exclusion >= 0);
  const int W = surface.cols, H = surface.rows;
  cv::Mat sidelobe(surface.size(), CV_8U, cv::Scalar(255));
  for (int dy = -exclusion; dy <= exclusion; ++dy)
    for (int dx = -exclusion; dx <= exclusion; ++dx)
      sidelobe.at<uchar>(((peak.y + dy) % H + H) % H, ((peak.x + dx) % W + W) % W) = 0;
  const double top = surface.at<float>(peak);
  cv::Scalar mean, std;
  cv::meanStdDev(surface, mean, std, sidelobe);
  double second = 0;
  cv::minMaxLoc(surface, nullptr, &second, nullptr, nullptr, sidelobe);
  *peak_to_sidelobe = std[0] > 0 ? (top - mean[0]) / std[0] : 0.0;
  *second_peak_ratio = top > 0 ? second / top : 1.0;
}

namespace {

struct Trial {
  double angle_deg = 0;
  cv::Point2d shift;
  double response = 0;
  double peak_to_sidelobe = 0, second_peak_ratio = 1;
};

// Band-pass (difference of Gaussians) and zero mean: the correlation then compares texture, not the slow
// brightness changes or the pixel-level noise, and the whitening of plain phase correlation (which weights
// the empty high frequencies as much as the texture's) is avoided.
cv::Mat bandPass(const cv::Mat& f) {
  cv::Mat a, b;
  cv::GaussianBlur(f, a, cv::Size(0, 0), 0.8);
  cv::GaussianBlur(f, b, cv::Size(0, 0), 6.0);
  cv::Mat d = a - b;
  d -= cv::mean(d)[0];
  return d;
}

// Cross-correlation by DFT; the peak's value normalized by the images' norms (a cosine similarity), its
// position refined by a parabola on each axis. Positive shift: the desired is the current moved by it.
Trial crossCorrelate(const cv::Mat& cur, const cv::Mat& des_spectrum, double des_norm, int exclusion) {
  cv::Mat spec, corr;
  cv::dft(cur, spec, cv::DFT_COMPLEX_OUTPUT);
  cv::mulSpectrums(des_spectrum, spec, spec, 0, true);
  cv::idft(spec, corr, cv::DFT_REAL_OUTPUT | cv::DFT_SCALE);
  double maxv;
  cv::Point loc;
  cv::minMaxLoc(corr, nullptr, &maxv, nullptr, &loc);
  const int W = corr.cols, H = corr.rows;
  auto at = [&](int x, int y) { return static_cast<double>(corr.at<float>((y + H) % H, (x + W) % W)); };
  auto refine = [](double l, double c, double r) {
    const double den = l - 2 * c + r;
    return den < 0 ? 0.5 * (l - r) / den : 0.0;
  };
  double sx = loc.x + refine(at(loc.x - 1, loc.y), maxv, at(loc.x + 1, loc.y));
  double sy = loc.y + refine(at(loc.x, loc.y - 1), maxv, at(loc.x, loc.y + 1));
  if (sx > W / 2.0) sx -= W;
  if (sy > H / 2.0) sy -= H;
  Trial t;
  t.shift = {sx, sy};
  t.response = maxv / std::max(1e-12, des_norm * cv::norm(cur));  // idft with DFT_SCALE: a plain dot product
  correlationPeakConfidence(corr, loc, exclusion, &t.peak_to_sidelobe, &t.second_peak_ratio);
  return t;
}

Trial correlate(const cv::Mat& cur_bp, const cv::Mat& des_spectrum, double des_norm, const cv::Mat& window,
                cv::Point2f centre, double angle_deg, int exclusion) {
  // getRotationMatrix2D turns counter-clockwise on screen (y down) for a positive angle, i.e. R(-angle)
  // in the image's (x right, y down) axes: ask for -angle to apply R(angle).
  const cv::Mat M = cv::getRotationMatrix2D(centre, -angle_deg, 1.0);
  cv::Mat rotated;
  cv::warpAffine(cur_bp, rotated, M, cur_bp.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  rotated = rotated.mul(window);
  Trial t = crossCorrelate(rotated, des_spectrum, des_norm, exclusion);
  t.angle_deg = angle_deg;
  return t;
}

}  // namespace

CoarseRegistration registerCoarse(const cv::Mat& current, const cv::Mat& desired, double u0, double v0,
                                  const CoarseRegistrationOptions& options) {
  options.validate();
  if (current.empty() || desired.empty() || current.size() != desired.size() || current.channels() != 1 ||
      desired.channels() != 1)
    throw Error("registerCoarse: the images must be non-empty, single-channel and of the same size");
  const cv::Mat cur = pyramidLevel(current, options.level);
  const cv::Mat des = pyramidLevel(desired, options.level);
  const double s = std::ldexp(1.0, -options.level);
  const cv::Point2f centre(static_cast<float>((u0 + 0.5) * s - 0.5),
                           static_cast<float>((v0 + 0.5) * s - 0.5));
  cv::Mat window;
  cv::createHanningWindow(window, cur.size(), CV_32F);
  const cv::Mat cur_bp = bandPass(cur);
  const cv::Mat des_w = bandPass(des).mul(window);
  cv::Mat des_spectrum;
  cv::dft(des_w, des_spectrum, cv::DFT_COMPLEX_OUTPUT);
  const double des_norm = cv::norm(des_w);

  std::vector<Trial> trials;
  const int n = static_cast<int>(std::floor(options.max_angle_deg / options.angle_step_deg + 1e-9));
  for (int k = -n; k <= n; ++k)
    trials.push_back(correlate(cur_bp, des_spectrum, des_norm, window, centre, k * options.angle_step_deg,
                               options.sidelobe_exclusion));
  std::size_t best = 0;
  for (std::size_t k = 1; k < trials.size(); ++k)
    if (trials[k].response > trials[best].response) best = k;

  Trial result = trials[best];
  if (best > 0 && best + 1 < trials.size()) {
    // Parabola through the best response and its neighbours, then correlate again at that angle.
    const double r0 = trials[best - 1].response, r1 = trials[best].response, r2 = trials[best + 1].response;
    const double den = r0 - 2 * r1 + r2;
    if (den < 0) {
      const double offset = 0.5 * (r0 - r2) / den;
      if (std::abs(offset) < 1) {
        const Trial refined =
            correlate(cur_bp, des_spectrum, des_norm, window, centre,
                      result.angle_deg + offset * options.angle_step_deg, options.sidelobe_exclusion);
        result = refined;
        result.response = std::max(refined.response, r1);
      }
    }
  }
  CoarseRegistration out;
  out.angle_rad = deg2rad(result.angle_deg);
  out.du = result.shift.x / s;
  out.dv = result.shift.y / s;
  out.response = result.response;
  out.peak_to_sidelobe = result.peak_to_sidelobe;
  out.second_peak_ratio = result.second_peak_ratio;
  return out;
}

}  // namespace semvs
