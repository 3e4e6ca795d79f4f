#include "semvs/devices/sim/simulated_sem.hpp"
#include "semvs/devices/sim/beam_from_settings.hpp"

#include "render_noise.hpp"
#include "render_plane.hpp"

#include <opencv2/core.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <mutex>
#include <sstream>
#include <vector>

namespace semvs {
namespace {

// Table 1 of Kudryavtsev et al., "Autofocus on moving object in SEM" (docs/references.md).
constexpr std::array<int, 5> kSpeeds = {1, 2, 3, 5, 8};
constexpr std::array<double, 5> kCycle = {0.057, 0.220, 0.380, 1.400, 10.600};
constexpr std::array<double, 5> kStd = {41.90, 34.67, 26.78, 13.81, 5.08};

void checkSpeed(int s, const char* who) {
  if (s < 1 || s > 8)
    throw Error(std::string(who) + ": scan speed " + std::to_string(s) + " is outside 1..8");
}

// Index i such that kSpeeds[i] <= s <= kSpeeds[i + 1], and the fraction between them.
void bracket(int s, int* i, double* f) {
  int k = 0;
  while (k < 3 && s > kSpeeds[k + 1]) ++k;
  *i = k;
  *f = static_cast<double>(s - kSpeeds[k]) / (kSpeeds[k + 1] - kSpeeds[k]);
}

uint64_t mix(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// A texture without its own raster levels is sampled on a grid twice as fine as the image pixel at the
// construction magnification (at most 4096 texels a side).
TexturePyramid rasterize(const SampleTexture& tex, double pixel) {
  double t = pixel / 2;
  const double side = std::max(tex.width(), tex.height());
  if (side / t > 4096) t = side / 4096;
  const int w = std::max(1, static_cast<int>(std::ceil(tex.width() / t)));
  const int h = std::max(1, static_cast<int>(std::ceil(tex.height() / t)));
  cv::Mat img(h, w, CV_32F);
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c)
      img.at<float>(r, c) =
          static_cast<float>(tex.sample((c + 0.5 - w / 2.0) * t, -(r + 0.5 - h / 2.0) * t, t));
  return TexturePyramid::build(img, t, tex.background());
}

}  // namespace

double scanCycleTime(int s) {
  checkSpeed(s, "scanCycleTime");
  int i;
  double f;
  bracket(s, &i, &f);
  return std::exp((1 - f) * std::log(kCycle[i]) + f * std::log(kCycle[i + 1]));
}

double scanNoiseStd(int s) {
  checkSpeed(s, "scanNoiseStd");
  int i;
  double f;
  bracket(s, &i, &f);
  return (1 - f) * kStd[i] + f * kStd[i + 1];
}

double scanSignalNoiseFraction(int s) {
  checkSpeed(s, "scanSignalNoiseFraction");
  return std::max(0.0, 0.4 * (5 - s) / 4.0);
}

struct SimulatedSem::Impl {
  // Every public method holds it; acquire() for the whole frame. Lock order: the SEM, then (through the pose
  // provider) the stage, never the other way round.
  mutable std::mutex mutex;
  SemSettings s;
  double W0 = 0;  // working distance at construction: where stage pose zero and the perspective scale refer
  MicroscopeLimits limits;
  std::shared_ptr<const SampleTexture> texture;
  TexturePyramid own_pyramid;
  const TexturePyramid* pyramid = nullptr;
  std::shared_ptr<Clock> clock;
  SamplePoseProvider cMs;
  double t_origin = 0;
  double drift_dir = 0;  // radians, in the image plane
  SemFault fault = SemFault::kNone;
  int fault_count = 0;
  uint64_t frame_index = 0;

  mutable PlaneRenderer renderer;
  ScanNoise noise;
  cv::Mat clean;
  std::vector<vpHomogeneousMatrix> band_poses;

  explicit Impl(uint64_t seed) : noise(mix(seed ^ 0x5e11)) {}

  double frameTime() const {
    // Table 1 is for 1024 x 768; at the same dwell time a frame takes time in proportion to its pixels.
    const double pixels = static_cast<double>(s.width) * s.height;
    return scanCycleTime(s.scan_speed) * pixels / (1024.0 * 768.0);
  }
  double sampleFocusDistance(double t) const {
    const RenderGeometry g = geometry();
    double z;
    // The optical axis is the line x = y = 0 under both projections: the pixel (u0, v0).
    const vpHomogeneousMatrix M = drifted(cMs(t), t);
    return PlaneRenderer::depthAt(g, M, g.camera.u0, g.camera.v0, &z)
               ? z
               : std::numeric_limits<double>::quiet_NaN();
  }

  // The renderer's projection, pixel centres at integer coordinates. Perspective: the camera frame's origin
  // at the projection centre cZ = W0 - perspective_distance, its px, py the scene's pixels per metre times
  // the distance to the plane cZ = W0, so that they hold on that plane (the one px_per_m_per_mag refers to;
  // focusing does not move it).
  CameraModel camera() const {
    CameraModel c;
    c.kind = s.projection;
    c.width = s.width;
    c.height = s.height;
    c.u0 = (s.width - 1) / 2.0;
    c.v0 = (s.height - 1) / 2.0;
    const double D = c.kind == CameraModelKind::kPerspective ? W0 - projectionCentreZ() : 1.0;
    c.px = s.pxPerMetre() * D;
    c.py = s.pyPerMetre() * D;
    return c;
  }
  double projectionCentreZ() const { return W0 - s.perspective_distance; }

  RenderGeometry geometry() const {
    RenderGeometry g;
    g.camera = camera();
    g.camera_z = s.projection == CameraModelKind::kPerspective ? projectionCentreZ() : 0.0;
    g.beam = beamModelFromSettings(s);
    g.focus_z = s.working_distance;
    return g;
  }

  vpHomogeneousMatrix drifted(const vpHomogeneousMatrix& M, double t) const {
    if (s.drift_speed <= 0) return M;
    const double d = s.drift_speed * (t - t_origin);
    vpHomogeneousMatrix T;
    T[0][3] = d * std::cos(drift_dir);
    T[1][3] = d * std::sin(drift_dir);
    return T * M;
  }

  // Brightness and contrast drift with working distance (lower electron yield away from the column).
  void gainOffset(double* gain, double* offset) const {
    const double dW = s.working_distance - W0;
    const double contrast = 255.0 * (1 + s.contrast_per_wd * dW);
    const double brightness = 127.5 * (1 + s.brightness_per_wd * dW);
    *gain = contrast;
    *offset = brightness - 0.5 * contrast;
  }

  // Largest image displacement (pixels) between two poses over the frame's corners, with the depth change
  // expressed in blur pixels: bands closer than a hundredth of a pixel are rendered together.
  bool samePose(const RenderGeometry& g, const vpHomogeneousMatrix& A, const vpHomogeneousMatrix& B) const {
    const vpHomogeneousMatrix D = A.inverse() * B;
    for (int c = 0; c < 4; ++c) {
      const double u = (c & 1) ? g.width() - 1 : 0, v = (c & 2) ? g.height() - 1 : 0;
      double za, zb;
      const bool ha = PlaneRenderer::depthAt(g, A, u, v, &za), hb = PlaneRenderer::depthAt(g, B, u, v, &zb);
      if (ha != hb) return false;
      if (ha && std::abs(g.beam.sigmaPixels(za - g.focus_z) - g.beam.sigmaPixels(zb - g.focus_z)) > 1e-3)
        return false;
    }
    // In pixels per metre on the sample (a perspective camera's px, py are in pixels).
    const double px = s.pxPerMetre(), py = s.pyPerMetre();
    const double scale = std::max(px, py) * std::max(g.width(), g.height()) / std::min(px, py);
    double rot = 0;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) rot = std::max(rot, std::abs(D[i][j] - (i == j ? 1.0 : 0.0)));
    const double trans = std::max(std::abs(D[0][3]), std::abs(D[1][3])) * std::max(px, py);
    return rot * scale < 0.01 && trans < 0.01;
  }

  void renderBands(const std::vector<vpHomogeneousMatrix>& poses, cv::Mat* out) {
    const RenderGeometry g = geometry();
    double gain, offset;
    gainOffset(&gain, &offset);
    const int H = g.height(), B = static_cast<int>(poses.size());
    int b = 0;
    while (b < B) {
      int e = b + 1;
      while (e < B && samePose(g, poses[b], poses[e])) ++e;
      const int r0 = b * H / B, r1 = e * H / B;
      renderer.render(*pyramid, g, poses[(b + e - 1) / 2], r0, r1, out, gain, offset);
      b = e;
    }
  }

  bool takeFault(SemFault f) {
    if (fault != f || fault_count <= 0) return false;
    if (--fault_count == 0) fault = SemFault::kNone;
    return true;
  }
  Status refused(const char* what) const {
    return Status(
        StatusCode::kCommunicationFailed,
        std::string("SEM: setting the ") + what + " failed: no answer from the microscope (injected fault)");
  }
};

SimulatedSem::SimulatedSem(const SemSettings& settings, std::shared_ptr<const SampleTexture> texture,
                           std::shared_ptr<Clock> clock, SamplePoseProvider cMs)
    : impl_(std::make_shared<Impl>(settings.seed)) {
  Impl& m = *impl_;
  if (!texture) throw Error("SimulatedSem: texture is null");
  if (!clock) throw Error("SimulatedSem: clock is null");
  if (!cMs) throw Error("SimulatedSem: the sample pose provider is empty");
  if (settings.width < 8 || settings.height < 8)
    throw Error("SimulatedSem: sem.image_size must be at least 8 x 8 pixels, got " +
                std::to_string(settings.width) + " x " + std::to_string(settings.height));
  for (const Status& st :
       {checkWorkingDistance(m.limits, settings.working_distance),
        checkMagnification(m.limits, settings.magnification), checkScanSpeed(m.limits, settings.scan_speed)})
    if (!st) throw Error("SimulatedSem: " + st.message());
  auto positive = [](double v, const char* key) {
    if (!(v > 0) || !std::isfinite(v)) {
      std::ostringstream os;
      os << "SimulatedSem: sem." << key << " must be positive and finite, got " << v;
      throw Error(os.str());
    }
  };
  positive(settings.pxPerMetre(), "px_per_m_per_mag (or px)");
  positive(settings.pyPerMetre(), "px_per_m_per_mag (or py)");
  // The renderer works in pixel coordinates of doubles and ints: keep px * py and the image's extent in
  // sample metres far from overflow and underflow (the scene file's bounds are tighter).
  for (const double v : {settings.pxPerMetre(), settings.pyPerMetre()})
    if (v < 1 || v > 1e12) {
      std::ostringstream os;
      os << "SimulatedSem: sem.px, py (pixels per metre on the sample) must be in [1, 1e12], got " << v;
      throw Error(os.str());
    }
  positive(settings.aperture, "aperture");
  positive(settings.screen_pixel, "screen_pixel");
  if (settings.projection == CameraModelKind::kPerspective)
    positive(settings.perspective_distance, "perspective_distance");
  if (!(settings.probe_size >= 0) || !(settings.noise_scale >= 0) || !(settings.drift_speed >= 0))
    throw Error("SimulatedSem: sem.probe_size, noise_scale and drift_speed must be >= 0");
  if (settings.scan_bands < 1)
    throw Error("SimulatedSem: sem.scan_bands must be at least 1, got " +
                std::to_string(settings.scan_bands));
  m.s = settings;
  m.W0 = settings.working_distance;
  m.texture = std::move(texture);
  m.clock = std::move(clock);
  m.cMs = std::move(cMs);
  m.t_origin = m.clock->now();
  m.drift_dir = (mix(settings.seed ^ 0xd21f7) >> 11) * (2 * kPi / 9007199254740992.0);
  m.pyramid = m.texture->pyramid();
  if (!m.pyramid) {
    m.own_pyramid = rasterize(*m.texture, 1.0 / m.s.pxPerMetre());
    m.pyramid = &m.own_pyramid;
  }
}

Status SimulatedSem::acquire(Frame* frame) {
  Impl& m = *impl_;
  if (!frame) return Status(StatusCode::kInvalidArgument, "SEM: acquire() needs a frame to fill");
  std::lock_guard<std::mutex> lock(m.mutex);
  if (m.takeFault(SemFault::kFrameTimeout)) {
    const double waited = m.frameTime() + m.limits.frame_timeout;
    m.clock->sleepFor(waited);
    std::ostringstream os;
    os << "SEM: no frame within " << waited << " s (frame time + the frame timeout of "
       << m.limits.frame_timeout << " s; injected fault)";
    return Status(StatusCode::kTimeout, os.str());
  }
  const double T = m.frameTime();
  const int B = std::clamp(m.s.scan_bands, 1, static_cast<int>(m.s.height));
  const double t_start = m.clock->now();
  // The stage keeps moving during the scan: its pose is taken at the middle of each band of lines.
  m.band_poses.resize(B);
  for (int b = 0; b < B; ++b) {
    m.clock->sleepFor(b == 0 ? T / (2 * B) : T / B);
    const double t = m.clock->now();
    m.band_poses[b] = m.drifted(m.cMs(t), t);
  }
  m.clock->sleepFor(T / (2 * B));

  if (m.takeFault(SemFault::kBlankFrame)) {
    frame->image.resize(m.s.height, m.s.width, 0);
  } else if (m.takeFault(SemFault::kSaturatedFrame)) {
    frame->image.resize(m.s.height, m.s.width, 255);
  } else {
    m.renderBands(m.band_poses, &m.clean);
    m.noise.apply(m.clean, scanNoiseStd(m.s.scan_speed) * m.s.noise_scale,
                  scanSignalNoiseFraction(m.s.scan_speed), &frame->image);
  }
  frame->image16.destroy();
  frame->scan_start = t_start;
  frame->timestamp = m.clock->now();
  frame->index = m.frame_index++;
  frame->working_distance = m.s.working_distance;
  frame->magnification = m.s.magnification;
  frame->scan_speed = m.s.scan_speed;
  frame->pixel_size = 1.0 / m.s.pxPerMetre();
  return Status::ok();
}

void SimulatedSem::renderNoiseFree(const vpHomogeneousMatrix& cMs, cv::Mat* image_f32) const {
  Impl& m = *impl_;
  std::lock_guard<std::mutex> lock(m.mutex);
  const std::vector<vpHomogeneousMatrix> one{cMs};
  m.renderBands(one, image_f32);
}

double SimulatedSem::sampleFocusDistance(double t) const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->sampleFocusDistance(t);
}

vpHomogeneousMatrix SimulatedSem::imagedSamplePose(double t) const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->drifted(impl_->cMs(t), t);
}

vpTranslationVector SimulatedSem::imageDrift(double t) const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->drifted(vpHomogeneousMatrix(), t).getTranslationVector();
}

double SimulatedSem::focusError(double t) const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->s.working_distance - impl_->sampleFocusDistance(t);
}

double SimulatedSem::depthOfField() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->s.depthOfField();
}
const SemSettings& SimulatedSem::settings() const {
  return impl_->s;
}

void SimulatedSem::injectFault(SemFault fault, int count) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->fault = count > 0 ? fault : SemFault::kNone;
  impl_->fault_count = fault == SemFault::kNone ? 0 : count;
}

double SimulatedSem::workingDistance() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->s.working_distance;
}

Status SimulatedSem::setWorkingDistance(double metres) {
  Impl& m = *impl_;
  std::lock_guard<std::mutex> lock(m.mutex);
  if (m.takeFault(SemFault::kSetRefused)) return m.refused("working distance");
  Status st = checkWorkingDistance(m.limits, metres);
  if (!st) return st;
  m.s.working_distance = metres;
  return Status::ok();
}

double SimulatedSem::magnification() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->s.magnification;
}

Status SimulatedSem::setMagnification(double magnification) {
  Impl& m = *impl_;
  std::lock_guard<std::mutex> lock(m.mutex);
  if (m.takeFault(SemFault::kSetRefused)) return m.refused("magnification");
  Status st = checkMagnification(m.limits, magnification);
  if (!st) return st;
  // Explicit px, py (a calibrated SEM) scale with the magnification as px_per_m_per_mag does.
  const double r = magnification / m.s.magnification;
  if (m.s.px > 0) m.s.px *= r;
  if (m.s.py > 0) m.s.py *= r;
  m.s.magnification = magnification;
  return Status::ok();
}

int SimulatedSem::scanSpeed() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->s.scan_speed;
}

Status SimulatedSem::setScanSpeed(int speed) {
  Impl& m = *impl_;
  std::lock_guard<std::mutex> lock(m.mutex);
  if (m.takeFault(SemFault::kSetRefused)) return m.refused("scan speed");
  Status st = checkScanSpeed(m.limits, speed);
  if (!st) return st;
  m.s.scan_speed = speed;
  return Status::ok();
}

double SimulatedSem::frameTime() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->frameTime();
}

double SimulatedSem::pixelSizeX() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return 1.0 / impl_->s.pxPerMetre();
}
double SimulatedSem::pixelSizeY() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return 1.0 / impl_->s.pyPerMetre();
}
unsigned SimulatedSem::width() const {
  return impl_->s.width;
}
unsigned SimulatedSem::height() const {
  return impl_->s.height;
}
const MicroscopeLimits& SimulatedSem::limits() const {
  return impl_->limits;
}
double SimulatedSem::u0() const {
  return (impl_->s.width - 1) / 2.0;
}
double SimulatedSem::v0() const {
  return (impl_->s.height - 1) / 2.0;
}
double SimulatedSem::projectionCentreZ() const {
  return impl_->projectionCentreZ();  // fixed at construction: no lock (a pose provider may ask)
}
CameraModel SimulatedSem::camera() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);  // the magnification may change from another thread
  return impl_->camera();
}
CameraModel SimulatedSem::parallelCamera() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  if (impl_->s.projection != CameraModelKind::kParallel)
    throw Error("SimulatedSem::parallelCamera: the scene's projection is perspective");
  return impl_->camera();
}

}  // namespace semvs
