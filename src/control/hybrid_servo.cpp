#include "semvs/control/hybrid_servo.hpp"

#include "semvs/devices/stage_prediction.hpp"
#include "semvs/features/frame_check.hpp"
#include "semvs/features/sharpness.hpp"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <limits>
#include <sstream>

namespace semvs {

const char* toString(StopReason r) {
  switch (r) {
    case StopReason::kConverged:
      return "converged";
    case StopReason::kIterationBudget:
      return "iteration budget exhausted";
    case StopReason::kDiverged:
      return "diverged";
    case StopReason::kLostTexture:
      return "lost texture";
    case StopReason::kFrameFailure:
      return "frame failure";
    case StopReason::kStageFault:
      return "stage fault";
    case StopReason::kStageLimit:
      return "stage limit";
    case StopReason::kNumericalFailure:
      return "numerical failure";
    case StopReason::kRegistrationFailed:
      return "registration failed";
    case StopReason::kStopped:
      return "stopped by request";
  }
  return "?";
}

namespace {

// The running mean of the depth error counts as settled when its std is within this factor of its steady
// std (the first pairs' weights have decayed).
constexpr double kSettledMeanStd = 1.25;
// A measured depth response is used when it is at least this many times its own std.
constexpr double kMinResponseSnr = 4.0;

// A stage command refused or cut short by a stop() from another thread (or a frame refused as stopped on
// request) ends the run as stopped, not as a fault: the operator (or a tool's interrupt) asked for it.
StopReason stageStopReason(const Status& s, StopReason otherwise) {
  return s.code() == StatusCode::kStopped ? StopReason::kStopped : otherwise;
}
}  // namespace

std::string ServoSummary::brief() const {
  std::ostringstream os;
  os << (converged ? "converged" : "not converged") << " after " << iterations << " iterations ("
     << semvs::toString(stop_reason) << (message.empty() ? "" : ": " + message) << ")";
  return os.str();
}

std::string ServoSummary::toString() const {
  return brief();
}

std::vector<PyramidStage> defaultPyramid() {
  std::vector<PyramidStage> p(3);
  p[0].level = 2, p[0].smoothing_sigma = 1.0, p[0].gradient = GradientSource::kMean;
  p[0].dofs = {true, true, false, false, false, true};
  p[0].exit_translation_px = 0.25, p[0].exit_rotation_deg = 0.02, p[0].max_iterations = 30;
  p[1].level = 1, p[1].smoothing_sigma = 1.0, p[1].gradient = GradientSource::kMean;
  p[1].exit_translation_px = 0.25, p[1].exit_rotation_deg = 0.01, p[1].max_iterations = 40;
  p[2].level = 0, p[2].smoothing_sigma = 0.0, p[2].gradient = GradientSource::kDesired;
  p[2].exit_translation_px = 0, p[2].exit_rotation_deg = 0, p[2].max_iterations = 1000;
  return p;
}

void HybridServoOptions::validate() const {
  auto bad = [](const std::string& what) { throw Error("HybridServoOptions." + what); };
  if (max_iterations < 1) bad("max_iterations: must be >= 1");
  registration.validate();
  lm.validate();
  if (max_registration_moves < 0) bad("max_registration_moves: must be >= 0");
  if (!(min_registration_psr >= 0)) bad("min_registration_psr: must be >= 0");
  if (!(max_registration_second_peak > 0 && max_registration_second_peak <= 1))
    bad("max_registration_second_peak: must be in (0, 1]");
  if (!(registration_agreement >= 0 && registration_agreement_px >= 0 && registration_agreement_deg >= 0))
    bad("registration_agreement, registration_agreement_px, registration_agreement_deg: must be >= 0");
  if (pyramid.empty()) bad("pyramid: needs at least one rung");
  for (std::size_t i = 0; i < pyramid.size(); ++i) {
    const PyramidStage& p = pyramid[i];
    if (p.level < 0 || p.level > 5) bad("pyramid[" + std::to_string(i) + "].level: must be in [0, 5]");
    if (!(p.smoothing_sigma >= 0)) bad("pyramid[" + std::to_string(i) + "].smoothing_sigma: must be >= 0");
    if (p.max_iterations < 1) bad("pyramid[" + std::to_string(i) + "].max_iterations: must be >= 1");
  }
  if (!(photometric_gain > 0 && photometric_gain <= 1)) bad("photometric_gain: must be in (0, 1]");
  if (!(depth_gain > 0 && depth_gain <= 1)) bad("depth_gain: must be in (0, 1]");
  if (!(depth_gain_fine > 0 && depth_gain_fine <= 1)) bad("depth_gain_fine: must be in (0, 1]");
  if (!(depth_gain_settle > 0 && depth_gain_settle <= 1)) bad("depth_gain_settle: must be in (0, 1]");
  if (!(settle_band >= 0)) bad("settle_band: must be >= 0");
  if (!(depth_filter >= 0 && depth_filter <= 1))
    bad("depth_filter: must be in [0, 1] (0: from the measured noise)");
  if (!(depth_min_filter > 0 && depth_min_filter <= 1)) bad("depth_min_filter: must be in (0, 1]");
  if (!(depth_least_filter > 0 && depth_least_filter <= depth_min_filter))
    bad("depth_least_filter: must be in (0, depth_min_filter]");
  if (!(max_depth_mean_std > 0)) bad("max_depth_mean_std: must be positive");
  if (!(converge_k >= 0)) bad("converge_k: must be >= 0");
  if (depth_response_frames < 2) bad("depth_response_frames: must be >= 2");
  if (!(max_goal_depth_std >= 0)) bad("max_goal_depth_std: must be >= 0");
  if (max_goal_frames < 1) bad("max_goal_frames: must be >= 1");
  if (!(extra_goal_depth_std > 0)) bad("extra_goal_depth_std: must be positive");
  if (!(response_stop_snr >= kMinResponseSnr)) bad("response_stop_snr: must be >= 4");
  if (!(response_stop_goal_std > 0)) bad("response_stop_goal_std: must be positive");
  if (!(target_depth_pair_std > 0)) bad("target_depth_pair_std: must be positive");
  if (!(drift_gain >= 0 && drift_gain <= 0.5)) bad("drift_gain: must be in [0, 0.5]");
  if (!(max_drift_speed >= 0)) bad("max_drift_speed: must be >= 0");
  if (slowest_scan_speed < 1 || slowest_scan_speed > 8) bad("slowest_scan_speed: must be in [1, 8]");
  if (!(converge_depth > 0)) bad("converge_depth: must be positive");
  if (depth_far_level < depth_level || depth_far_level > 5)
    bad("depth_far_level: must be in [depth_level, 5]");
  // gaussianSmooth's kernel holds at most 63 taps: sigma <= 10 px.
  if (!(depth_far_smoothing > 0 && depth_far_smoothing <= 10))
    bad("depth_far_smoothing: must be in (0, 10] pixels");
  if (!(far_switch > 0)) bad("far_switch: must be positive");
  if (!(far_switch_k >= 0)) bad("far_switch_k: must be >= 0");
  if (!(wobble > 0)) bad("wobble: must be positive");
  if (depth_level < 0 || depth_level > 4) bad("depth_level: must be in [0, 4]");
  if (!(max_linear_speed > 0) || !(max_angular_speed > 0))
    bad("max_linear_speed/max_angular_speed: must be positive");
  if (converge_consecutive < 1) bad("converge_consecutive: must be >= 1");
  if (!(max_residual_ratio == 0 || max_residual_ratio > 1)) bad("max_residual_ratio: must be 0 (off) or > 1");
  if (!(divergence_ratio > 1)) bad("divergence_ratio: must be > 1");
  if (!(saturated_fraction > 0 && saturated_fraction <= 1)) bad("saturated_fraction: must be in (0, 1]");
}

namespace {

// acquireDesired measures the depth levels 0 .. this for the choice (adapt_depth_level): above, a 1024-pixel
// frame is binned to 128 pixels, too few for the sharpness of a fine texture.
constexpr int kMaxAdaptedDepthLevel = 2;
// Sum and sum of squares of G over frames at one working distance.
struct LevelAccumulator {
  int n = 0;
  double sum = 0, sum_square = 0;
  void add(double G) { ++n, sum += G, sum_square += G * G; }
  double mean() const { return n > 0 ? sum / n : 0.0; }
  double squaredDeviations() const { return std::max(0.0, sum_square - n * mean() * mean()); }
};
// Per candidate level, the accumulators at W + j wobble (index j + 2).
using LevelAccumulators = std::vector<std::array<LevelAccumulator, 5>>;

// G of the candidate levels 0 .. n - 1 on one frame: the frame itself, then binned 2x2 from the level below
// (the only G the level choice needs; a WobbleMeter per level would add its far estimate each time).
class LevelGradientEnergy {
 public:
  explicit LevelGradientEnergy(int levels) : binned_(static_cast<std::size_t>(std::max(0, levels - 1))) {}
  void add(const cv::Mat& frame, int j, LevelAccumulators* g) {
    const cv::Mat* image = &frame;
    for (std::size_t l = 0; l < g->size(); ++l) {
      if (l > 0) {
        binImage(*image, 1, &binned_[l - 1]);
        image = &binned_[l - 1];
      }
      const double G = measureDefocus(*image, cv::Rect(), 3, false).gradient_energy;
      (*g)[l][static_cast<std::size_t>(j + 2)].add(G);
    }
  }

 private:
  std::vector<cv::Mat> binned_;
};

// The desired view's per-level sharpness from the accumulators: G at +- wobble, their frame-to-frame std
// pooled over the working distances, and the response where W +- 2 wobble and W are scanned.
std::vector<DesiredView::LevelSharpness> levelSharpness(const LevelAccumulators& g, double wobble) {
  std::vector<DesiredView::LevelSharpness> levels(g.size());
  for (std::size_t l = 0; l < g.size(); ++l) {
    // One noise for all working distances near the goal, pooled over them (more frames: a steadier std).
    double squares = 0;
    int n = 0, groups = 0;
    for (const LevelAccumulator& a : g[l])
      if (a.n > 0) squares += a.squaredDeviations(), n += a.n, ++groups;
    const double sd = n > groups ? std::sqrt(squares / (n - groups)) : 0.0;
    DesiredView::LevelSharpness& ls = levels[l];
    const LevelAccumulator &m2 = g[l][0], &m1 = g[l][1], &z = g[l][2], &p1 = g[l][3], &p2 = g[l][4];
    ls.G_plus = p1.mean(), ls.G_minus = m1.mean();
    ls.G_plus_std = ls.G_minus_std = sd;
    ls.frames_plus = p1.n, ls.frames_minus = m1.n;
    ls.noise_dof = n - groups;
    if (m2.n > 0 && z.n > 0 && p2.n > 0) {
      // D(W0) = G(W0 + wobble) - G(W0 - wobble); dD/dW ~ (D(W + wobble) - D(W - wobble)) / (2 wobble).
      ls.response = (p2.mean() - 2 * z.mean() + m2.mean()) / (2 * wobble);
      ls.response_std = sd * std::sqrt(1.0 / p2.n + 4.0 / z.n + 1.0 / m2.n) / (2 * wobble);
    }
  }
  return levels;
}

// A response at least kMinResponseSnr of its own std (setDesired uses it; a gain error within about 25 %).
bool responseMeasured(const DesiredView::LevelSharpness& ls) {
  return ls.response < 0 && ls.response_std > 0 && -ls.response > kMinResponseSnr * ls.response_std;
}
// The std of one pair's f^ (each frame's G scatter through the measured response), and of the goal f^*
// (from the G means at +- wobble).
double pairDepthStd(const DesiredView::LevelSharpness& ls) {
  return std::hypot(ls.G_plus_std, ls.G_minus_std) / std::abs(ls.response);
}
double goalDepthStd(const DesiredView::LevelSharpness& ls) {
  return pairDepthStd(ls) / std::sqrt(2.0) *
         std::sqrt(1.0 / std::max(1, ls.frames_plus) + 1.0 / std::max(1, ls.frames_minus));
}

// Which of the response's frames the level setDesired would pick still needs (acquireDesired's rounds).
struct ResponseNeed {
  bool noise = true;     // all five working distances: the pair std may still matter to the loop
  bool response = true;  // W +- 2 wobble and W
  bool goal = true;      // W +- wobble
  // W +- wobble after the depth_response_frames rounds: the goal f^* is still too noisy to converge on
  // (above extra_goal_depth_std), and fewer than max_goal_frames a side were scanned.
  bool more_goal = false;
};
ResponseNeed responseNeed(const LevelAccumulators& g, double wobble, const HybridServoOptions& o) {
  const std::vector<DesiredView::LevelSharpness> levels = levelSharpness(g, wobble);
  const int last = static_cast<int>(levels.size()) - 1;
  int best = -1;
  double best_std = std::numeric_limits<double>::infinity();
  for (int l = o.adapt_depth_level ? 0 : o.depth_level; l <= (o.adapt_depth_level ? last : o.depth_level);
       ++l) {
    if (l > last) break;
    const DesiredView::LevelSharpness& ls = levels[static_cast<std::size_t>(l)];
    if (responseMeasured(ls) && pairDepthStd(ls) < best_std) best = l, best_std = pairDepthStd(ls);
  }
  ResponseNeed need;
  if (best < 0) {
    // Before the first round the references already give the frames at +- wobble.
    const bool scanned = std::any_of(levels.begin(), levels.end(),
                                     [](const DesiredView::LevelSharpness& ls) { return ls.response != 0; });
    if (!scanned) need.noise = need.goal = false;
    return need;
  }
  const DesiredView::LevelSharpness& ls = levels[static_cast<std::size_t>(best)];
  // A more precise pair std changes the loop's depth band only where the band widens with it: k std of
  // the running mean above converge_depth. The mean over weights a(1 - a)^i of pairs whose neighbours
  // share a frame has the std s sqrt(a), and the weight set from the noise keeps it at the target down to
  // depth_min_filter: the band widens from s = converge_depth / (k sqrt(a_min)). Below that, by two std of
  // the std's own uncertainty (1 / sqrt(2 dof) relative), the std only sets the weight.
  const double upper = best_std * (1 + 2 / std::sqrt(2.0 * std::max(1, ls.noise_dof)));
  const double a_min = o.depth_filter > 0 ? o.depth_filter : o.depth_min_filter;
  need.noise = o.converge_k > 0 && upper * o.converge_k * std::sqrt(a_min) > o.converge_depth;
  need.response = -ls.response < o.response_stop_snr * ls.response_std;
  need.goal = goalDepthStd(ls) > o.response_stop_goal_std;
  need.more_goal = goalDepthStd(ls) > o.extra_goal_depth_std &&
                   std::min(ls.frames_plus, ls.frames_minus) < o.max_goal_frames;
  return need;
}

// The least predicted pair std of f^ over the levels setDesired may pick, among those whose response is
// measured (*measured true); where none is, among those whose response has the right sign, a rough figure
// that only chooses a scan speed (*measured false). Infinity where no level has such a response.
double leastPairDepthStd(const std::vector<DesiredView::LevelSharpness>& levels, const HybridServoOptions& o,
                         bool* measured) {
  double best = std::numeric_limits<double>::infinity(), rough = best;
  const int first = o.adapt_depth_level ? 0 : o.depth_level;
  const int last = o.adapt_depth_level ? static_cast<int>(levels.size()) - 1 : o.depth_level;
  for (int l = first; l <= last && l < static_cast<int>(levels.size()); ++l) {
    const DesiredView::LevelSharpness& ls = levels[static_cast<std::size_t>(l)];
    if (!(ls.response < 0)) continue;
    double& least = responseMeasured(ls) ? best : rough;
    least = std::min(least, pairDepthStd(ls));
  }
  *measured = std::isfinite(best);
  return *measured ? best : rough;
}

// The scan noise of two frames of one view (grey levels): the std of their difference over sqrt(2), the
// texture cancelling; 8 pixels of border left out.
double frameNoiseStd(const cv::Mat& a, const cv::Mat& b) {
  const int m = std::min({8, a.cols / 4, a.rows / 4});
  const cv::Rect inner(m, m, a.cols - 2 * m, a.rows - 2 * m);
  cv::Mat d;
  cv::subtract(a(inner), b(inner), d, cv::noArray(), CV_32F);
  return std::sqrt(d.dot(d) / (2.0 * static_cast<double>(d.total())));
}

// The first scan start and the last frame's end of the frames a desired view took (the microscope's clock).
struct ScanTimes {
  double first = std::numeric_limits<double>::quiet_NaN(), last = first;
  void add(const Frame& f) {
    if (!(f.scan_start >= first)) first = f.scan_start;
    if (!(f.timestamp <= last)) last = f.timestamp;
  }
};

// The fastest scan speed above the microscope's whose frame noise, probed with two frames at each speed in
// turn, is at most noise / sqrt(variance_ratio), or `slowest` if none is (not probed). The microscope is
// left at that speed.
Status slowerScanSpeed(Microscope& sem, int slowest, double noise, double variance_ratio, ScanTimes* times) {
  for (int v = sem.scanSpeed() + 1; v <= slowest; ++v) {
    if (const Status st = sem.setScanSpeed(v); !st) return st;
    if (v == slowest) break;
    Frame f;
    cv::Mat first;
    if (const Status st = sem.acquire(&f); !st) return st;
    times->add(f);
    asMat(f.image).copyTo(first);
    if (const Status st = sem.acquire(&f); !st) return st;
    times->add(f);
    const double n = frameNoiseStd(first, asMat(f.image));
    if (n > 0 && (noise / n) * (noise / n) >= variance_ratio) break;
  }
  return Status::ok();
}

PoseStd poseStd(const Vector6d& sd) {
  PoseStd p;
  p.x_m = sd(0), p.y_m = sd(1), p.z_m = sd(2);
  p.rx_deg = rad2deg(sd(3)), p.ry_deg = rad2deg(sd(4)), p.rz_deg = rad2deg(sd(5));
  return p;
}

// Sets W back after the wobble, a second time if the first attempt fails (one lost command on the link):
// a run must not end with the SEM defocused by the wobble. The status of the last attempt.
Status restoreWorkingDistance(Microscope& sem, double W) {
  const Status first = sem.setWorkingDistance(W);
  return first ? first : sem.setWorkingDistance(W);
}

}  // namespace

namespace {

// acquireDesired at the microscope's scan speed. may_slow_down: the caller will take the view again at a
// slower speed if its pair std is above the target, so the extra goal frames are not scanned then. *noise:
// the frame noise of the first two references (0 with one frame).
Status acquireAtScanSpeed(Microscope& sem, const HybridServoOptions& options, int frames,
                          const vpHomogeneousMatrix& cMs, bool may_slow_down, DesiredView* out, double* noise,
                          ScanTimes* times) {
  *noise = 0;
  cv::Mat first_reference;
  double reference_times = 0;
  const double W = sem.workingDistance(), wobble = options.wobble;
  WobbleMeter meter(options.depth_level, options.depth_far_level, options.depth_far_smoothing);
  // The candidate depth levels' G on every frame, per working distance W + j wobble (j = -2 .. 2; index
  // j + 2), for the level choice, the goal f^* and the noise of f^ (setDesired).
  const int candidate_levels = std::min(kMaxAdaptedDepthLevel, options.depth_far_level) + 1;
  LevelGradientEnergy level_G(candidate_levels);
  LevelAccumulators g(static_cast<std::size_t>(candidate_levels));
  auto measureLevels = [&](const Frame& f, int j) { level_G.add(asMat(f.image), j, &g); };
  Status result;
  double far_squares = 0;  // squared deviations of G_far from its side's mean, both sides
  // W +- wobble: the references (images and sharpness), the sides interleaved frame by frame so that both
  // have the same mean time: the SEM's slow image drift would otherwise offset one from the other (8 frames
  // of 1.4 s at 2 nm/s: 22 nm, and the loop alternated between matching each).
  cv::Mat acc[2];
  WobbleSample mean[2];
  LevelAccumulator far_G[2];
  Frame f;
  for (int k = 0; k < frames && result; ++k) {
    for (int side : {+1, -1}) {
      const int i = side > 0 ? 0 : 1;
      Status s = sem.setWorkingDistance(W + side * wobble);
      if (s) s = sem.acquire(&f);
      if (!s) {
        result = s;
        break;
      }
      times->add(f);
      const WobbleSample w = meter.measure(asMat(f.image));
      measureLevels(f, side);
      far_G[i].add(w.G_far);
      mean[i].G += w.G / frames, mean[i].G_far += w.G_far / frames,
          mean[i].dG_dvariance_far += w.dG_dvariance_far / frames;
      cv::Mat img;
      asMat(f.image).convertTo(img, CV_32F);
      reference_times += f.timestamp;
      if (side > 0 && k == 0) first_reference = img.clone();
      if (side > 0 && k == 1) *noise = frameNoiseStd(first_reference, img);
      if (acc[i].empty())
        acc[i] = img;
      else
        acc[i] += img;
    }
  }
  if (result) {
    for (int i = 0; i < 2; ++i) {
      acc[i] /= frames;
      far_squares += far_G[i].squaredDeviations();
    }
    out->image_plus = acc[0], out->image_minus = acc[1];
    out->plus = mean[0], out->minus = mean[1];
  }
  // W + j wobble, j = 2 .. -2: the response of each level's pair difference to the working distance (a
  // second difference of G: on a faint texture it needs more frames than the references), and more frames
  // at +- wobble for f^*. In rounds of one frame per working distance, while the chosen level needs them.
  const bool response = result && options.measure_depth_response && frames > 1;
  int response_frames = 0;
  // Past those rounds (adaptive_response_frames), W +- wobble alone while the goal f^* is too noisy to
  // converge on: its std falls as 1 / sqrt(frames), and the loop cannot average it away.
  for (int round = 0; response && result; ++round) {
    const bool extra = round >= options.depth_response_frames;
    if (extra && !options.adaptive_response_frames) break;
    ResponseNeed need;
    if (options.adaptive_response_frames) need = responseNeed(g, wobble, options);
    if (extra) need.noise = need.response = false, need.goal = need.more_goal;
    bool measured = false;
    if (extra && may_slow_down &&
        leastPairDepthStd(levelSharpness(g, wobble), options, &measured) > options.target_depth_pair_std)
      break;
    if (!need.noise && !need.response && !need.goal) break;
    for (int j = 2; j >= -2; --j) {
      if (!need.noise && !(std::abs(j) == 1 ? need.goal : need.response)) continue;
      Status s = sem.setWorkingDistance(W + j * wobble);
      Frame f;
      if (s) s = sem.acquire(&f);
      if (!s) {
        result = s;
        break;
      }
      times->add(f);
      measureLevels(f, j);
      ++response_frames;
    }
  }
  const Status restore_wd = restoreWorkingDistance(sem, W);
  if (!result) return result;
  if (!restore_wd) return restore_wd;
  out->working_distance = W;
  out->wobble = wobble;
  out->cMs = cMs;
  const std::vector<DesiredView::LevelSharpness> levels = levelSharpness(g, wobble);
  out->levels = frames > 1 ? levels : std::vector<DesiredView::LevelSharpness>();
  out->response_frames = response_frames;
  out->reference_time = reference_times / (2.0 * frames);
  out->reference_frames = frames;
  out->G_far_std = frames > 1 ? std::sqrt(far_squares / (2 * (frames - 1))) : 0.0;
  return Status::ok();
}

}  // namespace

Status acquireDesired(Microscope& sem, const HybridServoOptions& options, int frames,
                      const vpHomogeneousMatrix& cMs, DesiredView* out) {
  if (!out || frames < 1)
    return Status(StatusCode::kInvalidArgument, "acquireDesired: needs an output and frames >= 1");
  options.validate();
  bool adapt = options.adapt_scan_speed && options.measure_depth_response && frames > 1;
  const int slowest = std::min(options.slowest_scan_speed, sem.limits().scan_speed_max);
  // A microscope whose driver cannot set the scan speed (kNotSupported to setting the one it has) keeps
  // its speed, and the view gets its extra goal frames there.
  if (adapt && sem.setScanSpeed(sem.scanSpeed()).code() == StatusCode::kNotSupported) adapt = false;
  std::vector<DesiredView::ScanSpeedTrial> trials;
  ScanTimes times;
  for (;;) {
    DesiredView::ScanSpeedTrial t;
    t.scan_speed = sem.scanSpeed();
    const bool may_slow_down = adapt && t.scan_speed < slowest;
    if (const Status st =
            acquireAtScanSpeed(sem, options, frames, cMs, may_slow_down, out, &t.frame_noise_std, &times);
        !st)
      return st;
    t.pair_depth_std = leastPairDepthStd(out->levels, options, &t.response_measured);
    trials.push_back(t);
    if (!may_slow_down || !(t.frame_noise_std > 0) || t.pair_depth_std <= options.target_depth_pair_std)
      break;
    // On a faint texture the pair std falls about as the frame noise's variance (the noise's own share of G
    // dominates it; measured on the bank's low-contrast texture, faster still): the speed whose noise
    // promises the target; if it does not reach it, the next round goes slower again.
    // Aimed at 0.8 of the target: the pair std's own estimate from about 60 degrees of freedom is uncertain
    // by 1 / sqrt(2 dof), 9 %, and a speed that misses by a little costs a whole view more at the next one
    // (low contrast: speed 7 at 1.53 um, then 8: 17 min of microscope time).
    const double ratio = t.pair_depth_std / (0.8 * options.target_depth_pair_std);
    if (const Status st = slowerScanSpeed(sem, slowest, t.frame_noise_std, ratio, &times); !st) return st;
  }
  out->acquisition_time = times.last - times.first;
  out->scan_speed = sem.scanSpeed();
  out->scan_speed_trials = std::move(trials);
  return Status::ok();
}

DepthFeatureOptions HybridServoOptions::depthFeature() const {
  DepthFeatureOptions o;
  o.level = depth_level;
  o.far_level = depth_far_level;
  o.far_smoothing = depth_far_smoothing;
  o.far_switch = far_switch;
  o.far_switch_k = far_switch_k;
  o.filter = depth_filter;
  o.min_filter = depth_min_filter;
  // The running mean's std that makes k std equal to the tolerance: the tolerance then stays the band
  // wherever the noise allows it.
  o.filter_target_std = converge_depth / (converge_k > 0 ? converge_k : 2.0);
  o.max_steady_std = max_depth_mean_std;
  o.least_filter = depth_least_filter;
  return o;
}

HybridServo::HybridServo(Microscope& sem, Stage& stage, const vpHomogeneousMatrix& cMf,
                         const CameraModel& camera, const BeamModel& beam, const HybridServoOptions& options)
    : sem_(sem),
      stage_(stage),
      cMf_(cMf),
      camera_(camera),
      beam_(beam),
      options_(options),
      law_(cMf, options.lm),
      command_(6),
      applied_(6) {
  options_.validate();
  beam_.validate();
  camera_.validate();
  cMf_e_ = toEigen(cMf_);
  // The hybrid law's photometric rows and its depth are those of a parallel projection.
  if (camera_.kind != CameraModelKind::kParallel)
    throw Error("HybridServo: the camera must be parallel (the servo's law), not " +
                std::string(toString(camera_.kind)));
}

void HybridServo::setDesired(const DesiredView& d) {
  if (d.image_plus.empty() || d.image_minus.empty() || d.image_plus.size() != d.image_minus.size())
    throw Error("HybridServo::setDesired: needs the two desired images, of the same size");
  if (!(d.wobble > 0) || !(d.working_distance > 0))
    throw Error("HybridServo::setDesired: wobble and working_distance must be positive");
  desired_ = d;
  {
    const Eigen::Matrix4d cMs = toEigen(d.cMs);
    plane_normal_ = cMs.block<3, 1>(0, 2);
    axis_depth_ = std::abs(plane_normal_.z()) > 1e-6
                      ? plane_normal_.dot(cMs.block<3, 1>(0, 3)) / plane_normal_.z()
                      : cMs(2, 3);
  }
  have_depth_pose_ = false;
  const DepthPlane plane = DepthPlane::fromPose(d.cMs, CameraModelKind::kParallel);
  std::vector<PhotometricLevel> levels;
  for (const PyramidStage& p : options_.pyramid) levels.push_back({p.level, p.smoothing_sigma, p.gradient});
  try {
    photometric_ = PhotometricPyramidFeature(d.image_plus, d.image_minus, camera_, plane, levels);
    depth_ = makeDepthFeature(d);
  } catch (const Error& e) {
    photometric_ = PhotometricPyramidFeature();
    throw Error(std::string("HybridServo::setDesired: ") + e.what());
  }
}

DepthFeature HybridServo::makeDepthFeature(const DesiredView& d) {
  DepthFeatureOptions o = options_.depthFeature();
  depth_level_ = o.level;
  // Without the desired frames' measures the loop's own frame-to-frame noise of f^ includes the motion
  // and the model's gain error: the tolerance alone applies to the depth, as before.
  depth_std_known_ = false;
  depth_unmeasured_ = false;
  depth_noise_measured_ = false;
  goal_depth_std_ = 0;
  // The far estimate's noise at the goal from the references' scatter of G_far: where one far pair scatters
  // by about far_switch (500x), it may take over only beyond far_switch_k of its std.
  auto withFarNoise = [&d](DepthFeature f) {
    if (d.G_far_std > 0) f.setFarErrorStd(f.predictedFarPairStd(d.G_far_std, d.G_far_std));
    return f;
  };
  if (d.levels.empty() || static_cast<int>(d.levels.size()) <= o.level) {
    return withFarNoise(DepthFeature(d.image_plus, d.image_minus, d.plus, d.minus, d.wobble, beam_, o));
  }
  // The f^ of each candidate level, its noise predicted from the desired frames' scatter; the least noisy
  // one (on a fine texture level 0 keeps the signal, on a coarse or low-contrast one binning averages the
  // noise away first).
  DepthFeature best;
  double best_std = std::numeric_limits<double>::infinity();
  const int last = options_.adapt_depth_level ? static_cast<int>(d.levels.size()) - 1 : o.level;
  for (int l = options_.adapt_depth_level ? 0 : o.level; l <= last; ++l) {
    const DesiredView::LevelSharpness& ls = d.levels[static_cast<std::size_t>(l)];
    DepthFeatureOptions ol = o;
    ol.level = l;
    WobbleSample p = d.plus, m = d.minus;
    p.G = ls.G_plus, m.G = ls.G_minus;
    if (!(p.G > 0 && m.G > 0)) continue;
    DepthFeature f;
    try {
      f = DepthFeature(d.image_plus, d.image_minus, p, m, d.wobble, beam_, ol);
    } catch (const Error&) {
      continue;  // no texture at this level
    }
    // The measured response where it is measured well (4 std of its own: a gain error within about 25 %;
    // at 2 std a low-contrast start converged 13 um off, the response's error scaling the estimate), against
    // the model's, which the noise inflates 2 .. 250x on the bank's textures at level 0.
    const bool measured = responseMeasured(ls);
    if (measured) f.setMeasuredResponse(ls.response);
    const double sd = f.predictedPairStd(ls.G_plus_std, ls.G_minus_std);
    // A level whose response is not measured is not a candidate: its predicted noise is on the model's scale.
    if (measured && std::isfinite(sd) && sd < best_std) {
      best_std = sd, best = std::move(f), depth_level_ = l;
      goal_depth_std_ = goalDepthStd(ls);
    }
  }
  if (!std::isfinite(best_std)) {
    // No level's response stands out of its noise (a faint texture): the configured level and the model.
    depth_level_ = o.level;
    // Its noise is then on the model's scale, whose slope the noise inflates by an unknown factor: the stop
    // rule does not widen the depth band (depth_std_known_ false). Nor can it trust the estimate inside the
    // tolerance: on the low-contrast texture (model 9x too steep) runs declared convergence 10 .. 14 um off
    // once the photometric bands were right. The depth is not measurable there: no convergence.
    depth_unmeasured_ = true;
    return withFarNoise(DepthFeature(d.image_plus, d.image_minus, d.plus, d.minus, d.wobble, beam_, o));
  }
  depth_std_known_ = goal_depth_std_ <= options_.max_goal_depth_std;
  depth_noise_measured_ = true;
  best.setPriorErrorStd(best_std);
  best.preferPrior(true);
  return withFarNoise(std::move(best));
}

Vector6d HybridServo::photometricStepStd(int rung, double axis_depth) const {
  // The LM step delta = -A^-1 g with A = H + mu diag H, g = J^T e: for white noise of variance s^2 in e,
  // Cov(g) = s^2 H, so Cov(delta) = s^2 A^-1 H A^-1 on the rung's DoFs. s^2 is the residual's mean square:
  // near the goal the current frame's noise plus the averaged desired frames' (1/8 of it with 8 frames), so
  // slightly above the frame-to-frame scatter.
  const FeatureEquations& ph = photometric_eq_;
  Vector6d sd = Vector6d::Zero();
  if (ph.count < 1) return sd;
  const Matrix6d T = HybridLaw::pointToOrigin(axis_depth);
  const Matrix6d H = T.transpose() * ph.JtJ * T;
  const std::array<bool, 6>& mask = options_.pyramid[static_cast<std::size_t>(rung)].dofs;
  const double mu = law_.mu();
  Matrix6d A = Matrix6d::Identity(), Hm = Matrix6d::Zero();
  Vector6d scale = Vector6d::Ones();
  for (int r = 0; r < 6; ++r) {
    if (!mask[r]) continue;
    for (int c = 0; c < 6; ++c)
      if (mask[c]) A(r, c) = Hm(r, c) = H(r, c);
    A(r, r) += mu * H(r, r);
    if (!(A(r, r) > 0)) return Vector6d::Constant(std::numeric_limits<double>::infinity());
    scale(r) = 1.0 / std::sqrt(A(r, r));  // Jacobi scaling: metres and radians differ by the lever arm
  }
  const Matrix6d As = scale.asDiagonal() * A * scale.asDiagonal();
  const Matrix6d Ainv = scale.asDiagonal() * As.inverse() * scale.asDiagonal();
  const double s2 = ph.squared_error / static_cast<double>(ph.count);
  const Matrix6d C = s2 * Ainv * Hm * Ainv;
  for (int i = 0; i < 6; ++i) sd(i) = mask[i] ? std::sqrt(std::max(0.0, C(i, i))) : 0.0;
  return sd;
}

bool HybridServo::frameLost(const cv::Mat& image, std::string* why) const {
  FrameCheckOptions check;
  check.min_std = options_.lost_texture_min_std;
  check.saturated_fraction = options_.saturated_fraction;
  return semvs::frameLost(image, check, why);
}

// The change of the depth along the beam (SEM frame z) of the sample plane where the optical axis meets it,
// from the stage at `from` to the stage at `to` (the platform's rigid motion through cMf). The plane at
// `from` is taken to be the desired one: near the goal, where the running mean matters, the difference is of
// second order.
double HybridServo::axisDepthChange(const StagePose& from, const StagePose& to) const {
  auto platform = [this](const StagePose& p) {
    Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
    M.topLeftCorner<3, 3>() = rotationFromXyzFixed(deg2rad(p.rx_deg), deg2rad(p.ry_deg), deg2rad(p.rz_deg));
    M.topRightCorner<3, 1>() = Eigen::Vector3d(p.x, p.y, p.z);
    return Eigen::Matrix4d(cMf_e_ * M);
  };
  const Eigen::Matrix4d a = platform(from), b = platform(to);
  // The SEM-frame motion T = b a^-1 carries the plane (n, X) to (R n, R X + t).
  const Eigen::Matrix3d R = b.topLeftCorner<3, 3>() * a.topLeftCorner<3, 3>().transpose();
  const Eigen::Vector3d t = b.topRightCorner<3, 1>() - R * a.topRightCorner<3, 1>();
  const Eigen::Vector3d n = R * plane_normal_, X = R * Eigen::Vector3d(0, 0, axis_depth_) + t;
  if (!(std::abs(n.z()) > 1e-6)) return 0.0;
  return n.dot(X) / n.z() - axis_depth_;
}

void HybridServo::fineStep(const cv::Mat& frame, int parity, int rung, const StagePose& pose,
                           ServoIteration* out) {
  if (photometric_.empty()) throw Error("HybridServo::fineStep: setDesired() first");
  // The running mean of the depth error follows the stage's measured motion since the last frame
  // (e = f^ - f^* with f = W - cZ: a plane nearer the SEM by d raises e by d) before this frame's pair
  // enters.
  if (have_depth_pose_) depth_.shiftFiltered(-axisDepthChange(depth_pose_, pose));
  depth_pose_ = pose, have_depth_pose_ = true;
  // Features: this frame's sharpness with the previous frame's (the other wobble side) gives the depth
  // error; the photometric normal equations on the rung's level.
  depth_.update(frame, parity);
  photometric_.compute(frame, parity, rung, &photometric_eq_);
  depth_.equations(&depth_eq_);

  // The law. The depth gain: coarse rungs, the finest, and the finest once the depth has settled.
  const bool finest = rung + 1 == photometric_.rungs();
  const bool settled = depth_.filteredValid() && std::abs(depth_.filteredError()) < options_.settle_band;
  const double kz = !finest   ? options_.depth_gain
                    : settled ? options_.depth_gain_settle
                              : options_.depth_gain_fine;
  HybridLawInput in;
  in.photometric = &photometric_eq_;
  in.photometric_dofs = options_.pyramid[static_cast<std::size_t>(rung)].dofs;
  in.photometric_lambda = options_.photometric_gain / frame_time_;
  in.depth = options_.law == ServoLaw::kHybrid && depth_.valid() ? &depth_eq_ : nullptr;
  in.depth_lambda = kz / frame_time_;
  in.axis_depth = photometric_.axisDepth(rung, parity);
  in.pivot_in_base = pivotInBase(pose, stage_.pivot(), stage_.pivotMode());
  if (finest) in.twist_feedforward.head<2>() = drift_velocity_;
  law_.compute(in, &law_out_);
  // The integral of the x, y steps: with a drifting view the proportional part alone settles where
  // lambda step equals the drift; the integral takes that share over. Stable with the frame's delay for
  // drift_gain well below 1 (poles of the loop at 0.64 and 0.86 per frame for gain 0.5 and drift_gain 0.1).
  if (finest && options_.drift_gain > 0) {
    drift_velocity_ += options_.drift_gain * in.photometric_lambda * law_out_.step.head<2>();
    const double n = drift_velocity_.norm();
    if (n > options_.max_drift_speed) drift_velocity_ *= options_.max_drift_speed / n;
  }
  out->command = law_out_.command;
  out->step = law_out_.step;
  out->parity = parity;
  out->photometric_rms = photometric_eq_.rmsError();
  out->focus_error = depth_.valid() ? depth_.focusError() : std::numeric_limits<double>::quiet_NaN();
  out->desired_focus_error = depth_.desiredFocusError();
  out->mu = law_.mu();
  out->pose = pose;
  out->step_std = photometricStepStd(rung, in.axis_depth);
  out->filtered_depth_error = depth_.filteredValid() ? depth_.filteredError() : 0.0;
  if (in.depth) out->step_std(2) = depth_.filteredStd();
}

Status HybridServo::applyCommand(const Vector6d& xi_in, const StagePose& pose, ServoIteration* it,
                                 ServoSummary* summary) {
  const StageLimits& lim = stage_.limits();
  Vector6d xi = xi_in;
  // Saturation: one factor for the whole twist, so that the direction of the motion is kept.
  const double vmax = std::min(options_.max_linear_speed, lim.max_linear_speed);
  const double wmax = std::min(options_.max_angular_speed, lim.max_angular_speed);
  double k = 1;
  const double vn = xi.head<3>().norm(), wn = xi.tail<3>().norm();
  if (vn > vmax) k = std::min(k, vmax / vn);
  if (wn > wmax) k = std::min(k, wmax / wn);
  xi *= k;
  // Limits: the pose one cycle and a half ahead must stay inside, else halve the command.
  const double horizon = 1.5 * frame_time_;
  int halvings = 0;
  StagePose next;
  while (!predictedPoseAllowed(stage_, pose, xi, horizon, &next)) {
    if (++halvings > 12) {
      stage_.stop();
      const Status why = lim.check(next);
      return Status(
          StatusCode::kPoseUnreachable,
          "the next command would leave the stage's workspace: " +
              (why ? std::string("outside the travel about the origin with this pivot") : why.message()));
    }
    xi *= 0.5;
  }
  if (halvings > 0) ++summary->limit_interventions;
  if (!stage_.supportsVelocity()) {
    const Status st = streamTarget(xi, pose);
    if (st) it->command = xi;
    return st;
  }
  for (int i = 0; i < 6; ++i) command_[i] = xi(i);
  const Status s = stage_.setVelocity(command_, TwistFrame::kBase, &applied_);
  if (!s) return s;
  double diff = 0;
  for (int i = 0; i < 6; ++i)
    diff = std::max(diff, std::abs(applied_[i] - command_[i]) / std::max(1e-12, std::abs(command_[i])));
  if (diff > 1e-6) ++summary->stage_limit_violations;
  it->command = xi;
  return Status::ok();
}

Status HybridServo::streamTarget(const Vector6d& xi, const StagePose& pose) {
  // The pose the twist reaches in one loop period: the stage gets there before the next frame's target
  // replaces it, so that the motion per period is the velocity command's. The target passed the same
  // speed and workspace checks as a velocity command (it lies inside the 1.5-period horizon).
  MoveOptions mo;
  mo.wait = false;
  return stage_.move(predictPose(pose, xi, frame_time_, stage_.pivotMode()), mo);
}

namespace {
// Why a registration is not to be trusted ("" if it is): a weak or ambiguous correlation peak, or, after a
// move made on `previous`, an estimate that does not agree with that move having brought the view home (a
// false match moves the view somewhere unrelated and the next estimate points anywhere).
std::string registrationDistrust(const CoarseRegistration& reg, const CoarseRegistration* previous,
                                 const HybridServoOptions& o) {
  char buf[200];
  if (reg.response < o.min_registration_response) {
    std::snprintf(buf, sizeof buf, "correlation peak %.3f < %.3f", reg.response, o.min_registration_response);
    return buf;
  }
  if (reg.peak_to_sidelobe < o.min_registration_psr) {
    std::snprintf(buf, sizeof buf, "peak-to-sidelobe ratio %.1f < %.1f", reg.peak_to_sidelobe,
                  o.min_registration_psr);
    return buf;
  }
  if (reg.second_peak_ratio > o.max_registration_second_peak) {
    std::snprintf(buf, sizeof buf, "ambiguous match: second peak %.2f of the first > %.2f",
                  reg.second_peak_ratio, o.max_registration_second_peak);
    return buf;
  }
  if (!previous) return "";
  const double moved_px = std::hypot(previous->du, previous->dv), left_px = std::hypot(reg.du, reg.dv);
  const double moved_deg = std::abs(rad2deg(previous->angle_rad)),
               left_deg = std::abs(rad2deg(reg.angle_rad));
  if (left_px > o.registration_agreement * moved_px + o.registration_agreement_px ||
      left_deg > o.registration_agreement * moved_deg + o.registration_agreement_deg) {
    std::snprintf(buf, sizeof buf,
                  "successive estimates disagree: %.1f px, %.2f deg left after a move of %.1f px, %.2f deg",
                  left_px, left_deg, moved_px, moved_deg);
    return buf;
  }
  return "";
}
}  // namespace

ServoSummary HybridServo::run(const std::function<void(const ServoIteration&)>& on_iteration) {
  if (photometric_.empty()) throw Error("HybridServo::run: setDesired() first");
  ServoSummary summary;
  summary.depth_level = depth_level_;
  // Room for every iteration's record, so that the loop does not grow the history.
  summary.history.reserve(static_cast<std::size_t>(options_.max_iterations));
  // The desired view's f^* and noise figures hold at the scan speed it was taken at.
  if (desired_.scan_speed > 0 && sem_.scanSpeed() != desired_.scan_speed) {
    if (const Status st = sem_.setScanSpeed(desired_.scan_speed); !st) {
      summary.stop_reason = StopReason::kFrameFailure;
      summary.message = "setScanSpeed(" + std::to_string(desired_.scan_speed) +
                        ") to the desired view's speed: " + st.toString();
      return summary;
    }
  }
  frame_time_ = sem_.frameTime();
  law_.reset();
  depth_.reset();
  have_depth_pose_ = false;
  drift_velocity_.setZero();
  const double W = desired_.working_distance;
  const double delta = desired_.wobble;
  // A velocity command lasts until the next one: whatever throws below (a frame of another size, the caller's
  // callback, bad_alloc) must not leave the stage moving or the SEM at W +- delta.
  struct StopWhileUnwinding {
    Stage& stage;
    Microscope& sem;
    double W;
    int exceptions = std::uncaught_exceptions();
    ~StopWhileUnwinding() {
      if (std::uncaught_exceptions() > exceptions) {
        stage.stop();
        restoreWorkingDistance(sem, W);
      }
    }
  } stop_while_unwinding{stage_, sem_, W};
  Frame frame;
  int iteration = 0;
  bool first_frame = true;

  auto finish = [&](StopReason reason, const std::string& message) {
    const Status st = stage_.stop();
    const Status wd = restoreWorkingDistance(sem_, W);
    // A stage that did not acknowledge stop() may still be moving: that is what the user must hear first,
    // whatever ended the loop (a dead link also makes every reachability query answer "no", which would
    // otherwise read as a workspace limit).
    summary.stop_reason = st ? reason : StopReason::kStageFault;
    summary.converged = st && reason == StopReason::kConverged;
    summary.message = message;
    if (!st && reason != StopReason::kStageFault)
      summary.message = "stop() failed: " + st.toString() + "; the loop had ended with " +
                        semvs::toString(reason) + ": " + message;
    summary.working_distance_restored = wd.isOk();
    if (!wd) {
      char buf[96];
      std::snprintf(buf, sizeof buf, "; working distance not restored to W = %.6e m (tried twice): ", W);
      summary.message += buf + wd.toString();
    }
    summary.iterations = iteration;
    summary.end_time = frame.timestamp;
    return summary;
  };
  // One frame at W + side * delta, with every check; returns false (after stopping the stage) on failure.
  StopReason fail_reason = StopReason::kFrameFailure;
  std::string fail_message;
  auto grab = [&](int side, StagePose* pose) {
    Status s = sem_.setWorkingDistance(W + side * delta);
    if (!s) {
      fail_reason = StopReason::kFrameFailure;
      fail_message = "setWorkingDistance: " + s.toString();
      return false;
    }
    s = sem_.acquire(&frame);
    if (!s) {
      fail_reason = stageStopReason(s, StopReason::kFrameFailure);  // a SEM stopped on request too
      fail_message = "acquire: " + s.toString();
      return false;
    }
    if (first_frame) summary.start_time = frame.scan_start, first_frame = false;
    std::string why;
    if (frameLost(asMat(frame.image), &why)) {
      fail_reason = StopReason::kLostTexture;
      fail_message = why + " at frame " + std::to_string(frame.index);
      return false;
    }
    s = stage_.getPose(pose);
    if (!s) {
      fail_reason = StopReason::kStageFault;
      fail_message = "getPose: " + s.toString();
      return false;
    }
    return true;
  };

  // The velocity watchdog: a command the loop does not renew within a frame and a half (a frame that does
  // not come, a working-distance change that waits) stops the stage. The registration's blocking moves
  // come before any velocity command. A stage without a watchdog (kNotSupported) runs as before.
  struct RestoreCommandTimeout {
    Stage& stage;
    double previous;
    ~RestoreCommandTimeout() { stage.setCommandTimeout(previous); }
  } restore_command_timeout{stage_, stage_.commandTimeout()};
  if (const Status st = stage_.setCommandTimeout(commandTimeoutForPeriod(frame_time_));
      !st && st.code() != StatusCode::kNotSupported)
    return finish(StopReason::kStageFault, "setCommandTimeout: " + st.toString());

  // --- Look-and-move coarse registration ----------------------------------------------------------------
  if (options_.coarse_registration) {
    CoarseRegistration previous_reg;
    for (int move = 0; move <= options_.max_registration_moves; ++move) {
      StagePose pose;
      if (iteration + 2 > options_.max_iterations)
        return finish(StopReason::kIterationBudget, "during registration");
      if (!grab(+1, &pose)) return finish(fail_reason, fail_message);
      ++iteration;
      cv::Mat plus;
      asMat(frame.image).convertTo(plus, CV_32F);
      if (!grab(-1, &pose)) return finish(fail_reason, fail_message);
      ++iteration;
      const WobbleSample sp = depth_.measure(plus);
      const WobbleSample sm = depth_.measure(asMat(frame.image));
      double f = 0;
      const double e_depth = depth_.pairError(sp, sm, &f);
      const CoarseRegistration reg =
          registerCoarse(plus, desired_.image_plus, camera_.u0, camera_.v0, options_.registration);
      ServoIteration it;
      it.iteration = iteration;
      it.time = frame.timestamp;
      it.phase = "register";
      it.parity = -1;
      it.focus_error = f;
      it.desired_focus_error = depth_.desiredFocusError();
      it.pose = pose;
      const double dz = options_.law == ServoLaw::kHybrid && std::isfinite(e_depth) ? e_depth : 0.0;
      it.step << reg.du / camera_.px, reg.dv / camera_.py, dz, 0, 0, reg.angle_rad;
      it.registration_response = reg.response;
      it.registration_psr = reg.peak_to_sidelobe, it.registration_second_peak = reg.second_peak_ratio;
      const std::string distrust = registrationDistrust(reg, move > 0 ? &previous_reg : nullptr, options_);
      if (!distrust.empty()) {
        summary.history.push_back(it);
        if (on_iteration) on_iteration(it);
        return finish(StopReason::kRegistrationFailed, distrust + ": the desired view is not in sight");
      }
      previous_reg = reg;
      const bool done = std::hypot(reg.du, reg.dv) < options_.registration_done_px &&
                        std::abs(rad2deg(reg.angle_rad)) < options_.registration_done_deg &&
                        std::abs(dz) < 4 * options_.wobble;
      summary.history.push_back(it);
      if (on_iteration) on_iteration(it);
      if (done || move == options_.max_registration_moves) break;
      // The in-plane rigid motion about the optical axis (and the depth step) as one stage move.
      vpHomogeneousMatrix D;
      D.buildFrom(it.step(0), it.step(1), dz, 0, 0, reg.angle_rad);
      const StagePose target = displacePlatformInSem(pose, stage_.pivot(), cMf_, D);
      if (!stage_.isPoseReachable(target))
        return finish(StopReason::kStageLimit,
                      "registration move to " + target.toString() + " is not reachable");
      MoveOptions mo;
      mo.wait = true;
      const Status s = stage_.move(target, mo);
      if (!s) return finish(stageStopReason(s, StopReason::kStageFault), "move: " + s.toString());
      ++summary.registration_moves;
    }
  }

  // --- Closed loop, coarse to fine -----------------------------------------------------------------------
  std::size_t rung = 0;
  int on_rung = 0, small_steps = 0, converged_count = 0, diverging = 0;
  // The finest rung's residual the noise alone leaves (HybridServoOptions::max_residual_ratio); infinity
  // where it is not known.
  double residual_limit = std::numeric_limits<double>::infinity();
  {
    const PyramidStage& last = options_.pyramid.back();
    const double noise =
        desired_.scan_speed_trials.empty() ? 0.0 : desired_.scan_speed_trials.back().frame_noise_std;
    if (options_.max_residual_ratio > 0 && last.level == 0 && last.smoothing_sigma == 0 && noise > 0 &&
        desired_.reference_frames > 0)
      residual_limit = options_.max_residual_ratio * noise * std::sqrt(1.0 + 1.0 / desired_.reference_frames);
  }
  bool residual_high = false;
  double best_rms = std::numeric_limits<double>::infinity();
  int parity = +1;
  law_.reset();
  const std::size_t rungs = static_cast<std::size_t>(photometric_.rungs());
  while (iteration < options_.max_iterations) {
    StagePose pose;
    if (!grab(parity, &pose)) return finish(fail_reason, fail_message);
    ++iteration;
    ServoIteration it;
    it.iteration = iteration;
    it.time = frame.timestamp;
    it.phase = "level" + std::to_string(options_.pyramid[rung].level);
    fineStep(asMat(frame.image), parity, static_cast<int>(rung), pose, &it);
    if (!it.command.allFinite() || !it.step.allFinite()) {
      summary.history.push_back(it);
      return finish(StopReason::kNumericalFailure, "the control law produced a non-finite command");
    }
    ++on_rung;

    // Divergence: the photometric error grows far above the best seen on this rung.
    best_rms = std::min(best_rms, it.photometric_rms);
    diverging = it.photometric_rms > options_.divergence_ratio * best_rms ? diverging + 1 : 0;
    if (diverging >= options_.divergence_patience) {
      summary.history.push_back(it);
      if (on_iteration) on_iteration(it);
      char buf[200];
      std::snprintf(buf, sizeof buf, "photometric RMS %.2f is %.1f times the best %.2f on %s",
                    it.photometric_rms, it.photometric_rms / best_rms, best_rms, it.phase.c_str());
      return finish(StopReason::kDiverged, buf);
    }

    const PyramidStage& ps = options_.pyramid[rung];
    const bool finest = rung + 1 == rungs;
    if (finest) {
      const Matrix6d M = law_.commandToSampleTwist(pivotInBase(pose, stage_.pivot(), stage_.pivotMode()));
      HybridLaw::singularValues(photometric_eq_, M, options_.law == ServoLaw::kHybrid,
                                &summary.jacobian_singular_values, &summary.photometric_singular_values);
    }
    const double pix = std::ldexp(1.0, ps.level) / camera_.px;
    // Each DoF within its tolerance or, where the estimate is noisier than that, within k predicted std.
    const double k = options_.converge_k;
    auto within = [&](double value, double tolerance, double sd) {
      return std::abs(value) < std::max(tolerance, k * sd);
    };
    // The depth band widens with the running mean's steady std (errorStd sqrt(weight)), not with the larger
    // one of a mean that still holds its first pairs: carried with the stage's motion those are unbiased, but
    // a band of 2 of their std let Solvay starts stop 1.2 to 1.7 um off after 23 iterations.
    // Where the desired view measured the depth's noise, the depth converges only where the goal f^* and the
    // running mean are both precise enough (max_goal_depth_std, max_depth_mean_std): on the sparse texture
    // the band stayed converge_depth over a goal 0.8 um and a mean 0.9 um noisy, and 16 of 20 starts stopped
    // as converged 1.1 to 3.4 um off.
    const bool depth_precise =
        !depth_noise_measured_ ||
        (depth_std_known_ && depth_.steadyFilteredStd() <= options_.max_depth_mean_std * (1 + 1e-9));
    const bool depth_ok =
        options_.law != ServoLaw::kHybrid ||
        (!depth_unmeasured_ && depth_precise && depth_.filteredValid() &&
         (!depth_std_known_ || depth_.filteredStd() <= kSettledMeanStd * depth_.steadyFilteredStd()) &&
         within(depth_.filteredError(), options_.converge_depth,
                depth_std_known_ ? depth_.steadyFilteredStd() : 0.0));
    if (finest) {
      summary.final_pose_std = poseStd(it.step_std);
      summary.final_pose_std.z_m = std::hypot(it.step_std(2), goal_depth_std_);
      residual_high = it.photometric_rms > residual_limit;
      const bool small = !residual_high &&
                         within(it.step(0), options_.converge_translation, it.step_std(0)) &&
                         within(it.step(1), options_.converge_translation, it.step_std(1)) &&
                         within(it.step(5), options_.converge_rotation_z, it.step_std(5)) &&
                         within(it.step(3), options_.converge_rotation_xy, it.step_std(3)) &&
                         within(it.step(4), options_.converge_rotation_xy, it.step_std(4)) && depth_ok;
      converged_count = small ? converged_count + 1 : 0;
      if (converged_count >= options_.converge_consecutive) {
        summary.history.push_back(it);
        if (on_iteration) on_iteration(it);
        return finish(StopReason::kConverged, "the estimated remaining displacement is below the tolerances");
      }
    } else {
      const bool small = std::hypot(it.step(0), it.step(1)) < ps.exit_translation_px * pix &&
                         std::abs(rad2deg(it.step(5))) < ps.exit_rotation_deg;
      small_steps = small ? small_steps + 1 : 0;
    }

    const Status s = applyCommand(it.command, pose, &it, &summary);
    summary.history.push_back(it);
    if (on_iteration) on_iteration(it);
    if (!s) {
      return finish(stageStopReason(s, s.code() == StatusCode::kPoseUnreachable ? StopReason::kStageLimit
                                                                                : StopReason::kStageFault),
                    (stage_.supportsVelocity() ? "setVelocity: " : "move: ") + s.toString());
    }
    if (!finest && (small_steps >= 2 || on_rung >= ps.max_iterations)) {
      ++rung;
      on_rung = 0, small_steps = 0, diverging = 0;
      best_rms = std::numeric_limits<double>::infinity();
      law_.reset();
    }
    parity = -parity;
  }
  return finish(
      StopReason::kIterationBudget,
      "no convergence within " + std::to_string(options_.max_iterations) + " iterations" +
          (depth_unmeasured_ && options_.law == ServoLaw::kHybrid
               ? " (the depth response to the focus was not measurable on the desired view)"
           : depth_noise_measured_ && options_.law == ServoLaw::kHybrid && !depth_std_known_
               ? " (the desired view's goal depth is too noisy to converge on)"
           : depth_noise_measured_ && options_.law == ServoLaw::kHybrid &&
                   depth_.steadyFilteredStd() > options_.max_depth_mean_std * (1 + 1e-9)
               ? " (the depth estimate is too noisy to converge on)"
           : residual_high ? " (the photometric residual stays above what the frame noise leaves: the "
                             "view does not match the desired one)"
                           : ""));
}

}  // namespace semvs
