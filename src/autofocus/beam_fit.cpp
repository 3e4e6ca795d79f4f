#include "semvs/autofocus/beam_fit.hpp"

#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "semvs/features/defocus.hpp"
#include "semvs/features/sharpness.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <sstream>

namespace semvs {

namespace {

constexpr double kBinWidth = 0.01;  // cycles per pixel

// The windowed image's DFT (complex, CV_32FC2).
cv::Mat spectrum(const cv::Mat& image) {
  cv::Mat f;
  image.convertTo(f, CV_32F);
  f -= cv::mean(f)[0];
  cv::Mat window;
  cv::createHanningWindow(window, f.size(), CV_32F);
  f = f.mul(window);
  cv::Mat out;
  cv::dft(f, out, cv::DFT_COMPLEX_OUTPUT);
  return out;
}

// Per radial bin: the mean cross power Re(A conj B) and the mean noise power |A - B|^2 / 2, with counts.
struct RadialSpectrum {
  std::vector<double> cross, noise;
  std::vector<int> count;
};

RadialSpectrum radial(const cv::Mat& A, const cv::Mat& B, double max_frequency) {
  const int bins = static_cast<int>(std::ceil(max_frequency / kBinWidth)) + 1;
  RadialSpectrum r{std::vector<double>(bins, 0.0), std::vector<double>(bins, 0.0), std::vector<int>(bins, 0)};
  const int h = A.rows, w = A.cols;
  for (int y = 0; y < h; ++y) {
    const double fy = (y <= h / 2 ? y : y - h) / static_cast<double>(h);
    const cv::Vec2f* a = A.ptr<cv::Vec2f>(y);
    const cv::Vec2f* b = B.ptr<cv::Vec2f>(y);
    for (int x = 0; x < w; ++x) {
      const double fx = (x <= w / 2 ? x : x - w) / static_cast<double>(w);
      const double f = std::hypot(fx, fy);
      const int bin = static_cast<int>(f / kBinWidth + 0.5);
      if (bin >= bins) continue;
      r.cross[bin] += a[x][0] * b[x][0] + a[x][1] * b[x][1];
      const double dr = a[x][0] - b[x][0], di = a[x][1] - b[x][1];
      r.noise[bin] += 0.5 * (dr * dr + di * di);
      ++r.count[bin];
    }
  }
  for (int i = 0; i < bins; ++i)
    if (r.count[i] > 0) r.cross[i] /= r.count[i], r.noise[i] /= r.count[i];
  return r;
}

bool usable(const RadialSpectrum& s, int bin, double snr) {
  // The mean of n products of independent noise terms has a std of about the noise power / sqrt(n).
  return s.count[bin] > 0 && s.cross[bin] > snr * s.noise[bin] / std::sqrt(static_cast<double>(s.count[bin]));
}

}  // namespace

void BeamFitOptions::validate() const {
  if (!(span > 0) || !std::isfinite(span)) throw Error("beam fit options: span must be positive and finite");
  if (steps < 5 || steps % 2 == 0) throw Error("beam fit options: steps must be odd and at least 5");
  if (settle_frames < 0 || settle_frames > 100)
    throw Error("beam fit options: settle_frames must be in [0, 100]");
  if (!(min_frequency > 0) || !(max_frequency > min_frequency) || !(max_frequency <= 0.5))
    throw Error("beam fit options: need 0 < min_frequency < max_frequency <= 0.5 cycles per pixel");
  if (!(min_signal_to_noise > 0) || !std::isfinite(min_signal_to_noise))
    throw Error("beam fit options: min_signal_to_noise must be positive and finite");
  if (!(end_sigma >= 0) || !std::isfinite(end_sigma))
    throw Error("beam fit options: end_sigma must be finite and >= 0 pixels");
  if (!(max_span >= span) || !std::isfinite(max_span))
    throw Error("beam fit options: max_span must be finite and >= span");
}

double relativeBlurVariance(const cv::Mat& ref_a, const cv::Mat& ref_b, const cv::Mat& a, const cv::Mat& b,
                            const BeamFitOptions& o) {
  o.validate();
  const RadialSpectrum ref = radial(spectrum(ref_a), spectrum(ref_b), o.max_frequency);
  const RadialSpectrum cur = radial(spectrum(a), spectrum(b), o.max_frequency);
  // ln(C / C_ref) = -4 pi^2 dvar f^2: least squares through the origin, weighted by the bins' counts.
  double num = 0, den = 0;
  int used = 0;
  for (size_t i = 0; i < ref.cross.size(); ++i) {
    const double f = i * kBinWidth;
    if (f < o.min_frequency || f > o.max_frequency) continue;
    if (!usable(ref, static_cast<int>(i), o.min_signal_to_noise) ||
        !usable(cur, static_cast<int>(i), o.min_signal_to_noise))
      continue;
    const double y = std::log(cur.cross[i] / ref.cross[i]), x = 4 * kPi * kPi * f * f, w = ref.count[i];
    num += w * x * y;
    den += w * x * x;
    ++used;
  }
  if (used < 3) return NAN;
  return -num / den;
}

BeamFitResult fitBeamParabola(const std::vector<double>& wd, const std::vector<double>& dvar,
                              double pixel_size) {
  BeamFitResult r;
  r.working_distance = wd;
  r.variance_difference = dvar;
  std::vector<int> rows;
  for (size_t i = 0; i < wd.size() && i < dvar.size(); ++i)
    if (std::isfinite(wd[i]) && std::isfinite(dvar[i])) rows.push_back(static_cast<int>(i));
  if (rows.size() < 4 || !(pixel_size > 0)) {
    r.message = "beam fit: fewer than 4 frames with a measured blur";
    return r;
  }
  double centre = 0;
  for (int i : rows) centre += wd[i];
  centre /= rows.size();
  Eigen::MatrixXd A(rows.size(), 3);
  Eigen::VectorXd y(rows.size());
  for (size_t k = 0; k < rows.size(); ++k) {
    const double x = (wd[rows[k]] - centre) * 1e6;  // um, for the conditioning
    A.row(k) << x * x, x, 1.0;
    y(k) = dvar[rows[k]];
  }
  const Eigen::Vector3d c = A.colPivHouseholderQr().solve(y);
  const Eigen::VectorXd e = y - A * c;
  const int dof = static_cast<int>(rows.size()) - 3;
  const double s2 = dof > 0 ? e.squaredNorm() / dof : NAN;
  const Eigen::Matrix3d cov = s2 * (A.transpose() * A).inverse();
  r.rms = std::sqrt(e.squaredNorm() / rows.size());
  if (!(c(0) > 0)) {
    r.message = "beam fit: the blur does not grow away from focus (curvature " + std::to_string(c(0)) + ")";
    return r;
  }
  // dvar = (2 alpha / (2.3548 p))^2 x^2 with x in metres: c0 per um^2 is that times 1e-12.
  const double k = std::sqrt(c(0) * 1e12);
  r.alpha = k * kFwhmToSigma * pixel_size / 2;
  r.alpha_std = r.alpha * 0.5 * std::sqrt(cov(0, 0)) / c(0);
  r.focus = centre - 0.5 * c(1) / c(0) * 1e-6;
  r.ok = true;
  std::ostringstream m;
  m << "alpha " << r.alpha << " +- " << r.alpha_std << " rad from " << rows.size() << " frames, rms " << r.rms
    << " px^2";
  r.message = m.str();
  return r;
}

namespace {

BeamFitResult scanAndFit(Microscope& microscope, double focus, double span, const BeamFitOptions& o) {
  std::vector<cv::Mat> a(o.steps), b(o.steps);
  std::vector<double> wd(o.steps);
  BeamFitResult failed;
  for (int i = 0; i < o.steps; ++i) {
    wd[i] = focus + span * (static_cast<double>(i) / (o.steps - 1) - 0.5);
    Status st = microscope.setWorkingDistance(wd[i]);
    Frame frame;
    for (int k = 0; k < o.settle_frames && st; ++k) st = microscope.acquire(&frame);
    if (st) st = microscope.acquire(&frame);
    if (st) a[i] = asMat(frame.image).clone(), st = microscope.acquire(&frame);
    if (st) b[i] = asMat(frame.image).clone();
    if (!st) {
      microscope.setWorkingDistance(focus);
      failed.message = "beam fit at working distance " + std::to_string(wd[i]) + " m: " + st.toString();
      return failed;
    }
  }
  const Status back = microscope.setWorkingDistance(focus);
  const int ref = o.steps / 2;
  std::vector<double> dvar(o.steps);
  for (int i = 0; i < o.steps; ++i) dvar[i] = relativeBlurVariance(a[ref], b[ref], a[i], b[i], o);
  BeamFitResult r = fitBeamParabola(wd, dvar, microscope.pixelSizeX());
  if (!back) r.ok = false, r.message = "setting the working distance back to the focus: " + back.toString();
  return r;
}

}  // namespace

BeamFitResult measureBeam(Microscope& microscope, double focus, const BeamFitOptions& o) {
  o.validate();
  BeamFitResult r = scanAndFit(microscope, focus, o.span, o);
  if (!r.ok || o.end_sigma <= 0) return r;
  // The PSF sigma at the span's ends by the fitted alpha: 2 alpha (span / 2) / (2.3548 p).
  const double p = microscope.pixelSizeX();
  const double end = r.alpha * o.span / (2.3548 * p);
  if (!(end > 0) || end >= o.end_sigma) return r;
  const MicroscopeLimits& lim = microscope.limits();
  double span = std::min(o.max_span, o.span * o.end_sigma / end);
  span = std::min(span, 2 * std::min(focus - lim.working_distance_min, lim.working_distance_max - focus));
  if (!(span > 1.2 * o.span)) return r;
  BeamFitResult wide = scanAndFit(microscope, focus, span, o);
  if (!wide.ok) return r;
  std::ostringstream note;
  note.precision(3);
  note << " (span widened to " << span * 1e6 << " um: over " << o.span * 1e6 << " um the blur reached sigma "
       << end << " px only)";
  wide.message += note.str();
  return wide;
}

}  // namespace semvs
