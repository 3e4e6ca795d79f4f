#pragma once
// The scene file: a contract between the simulator, the tools and their checks. Keys as
// written in docs/scene-file.md; unknown keys are refused so that a typo does not pass silently.
//
//   sem:    image_size [w, h], magnification, px_per_m_per_mag (or px, py), working_distance, aperture,
//           screen_pixel, scan_speed, projection (parallel|perspective), seed, and optional extras
//   sample: texture (a relative path is relative to the scene file), texture_pixel_size
//   stage:  initial_pose, desired_pose ([x, y, z] metres, [rx, ry, rz] degrees)

#include "semvs/camera/camera_model.hpp"
#include "semvs/core/pose.hpp"

#include <cstdint>
#include <optional>
#include <string>

namespace semvs {

struct SemSettings {
  unsigned width = 1024, height = 768;
  double magnification = 1000;
  double px_per_m_per_mag = 8970;    // px = py = this * magnification unless px, py are given
  double px = 0, py = 0;             // pixels per metre on the sample; 0 means "from px_per_m_per_mag"
  double working_distance = 5.0e-3;  // metres: the focus plane, and where stage pose zero puts the sample
  double aperture = 30.0e-6;         // metres (A in DOF = 2 delta WD / (A M))
  double screen_pixel = 1.0e-4;      // metres (delta)
  int scan_speed = 2;                // 1 .. 8, Table 1 of Kudryavtsev et al.
  CameraModelKind projection = CameraModelKind::kParallel;  // the camera model's kind
  uint64_t seed = 1;

  // Optional extras (keys of the same names under sem:).
  double probe_size = 0;                // d0, metres; 0 means half a pixel at this magnification
  double perspective_distance = 20e-3;  // metres from the projection centre to the focus plane (perspective)
  double drift_speed = 2e-10;      // metres per second of slow image drift (random direction); 0 disables
  double noise_scale = 1.0;        // multiplies Table 1's noise std (0 gives a noise-free image)
  double brightness_per_wd = 0.0;  // relative brightness change per metre of working distance change
  double contrast_per_wd = 0.0;    // relative contrast change per metre of working distance change
  int scan_bands = 16;             // bands of scan lines over which the stage pose is sampled

  // Pixels per metre actually used.
  double pxPerMetre() const { return px > 0 ? px : px_per_m_per_mag * magnification; }
  double pyPerMetre() const { return py > 0 ? py : px_per_m_per_mag * magnification; }
  // DOF = 2 delta WD / (A M), metres.
  double depthOfField() const { return 2 * screen_pixel * working_distance / (aperture * magnification); }
};

struct SampleSettings {
  std::string texture;                // absolute path after loading
  double texture_pixel_size = 20e-9;  // metres per texture pixel on the sample
};

struct StageSettings {
  StagePose initial_pose;
  StagePose desired_pose;
  // cMf, the stage base in the SEM frame, as a stage pose (metres, degrees, R = Rz Ry Rx); unset: the
  // simulator's default (semFromStageBase, devices/sim/simulation.hpp). Bounds: kSceneMaxCmfOffset.
  std::optional<StagePose> sem_from_stage_base;
};

struct Scene {
  std::string path;  // the file it came from ("" if built in code)
  SemSettings sem;
  SampleSettings sample;
  StageSettings stage;
};

// Bounds of the scene file (docs/scene-file.md says why). The image size bounds a frame's memory (the
// renderer keeps about 40 bytes per pixel for a tilted sample); the pixel scales keep the renderer's pixel
// coordinates far from overflow; the blur budget bounds a frame's time: the Gaussian blur (sigma, pixels)
// at the scene's own depth from focus plus kSceneBlurDepthOfFields must stay within
// kSceneMaxBlurSigmaPixels (a 1024 x 768 frame at sigma 256 px costs about 0.3 s, at 1024 px 4 s).
constexpr unsigned kSceneMinImageSide = 16, kSceneMaxImageSide = 8192;
constexpr double kSceneMaxImagePixels = 16777216;  // 4096 x 4096
constexpr double kSceneMinPixelsPerMetre = 1e3, kSceneMaxPixelsPerMetre = 1e11;
constexpr double kSceneMaxBeamHalfAngle = 0.1;  // radians; SEM beams converge by a few milliradians
constexpr double kSceneMaxBlurSigmaPixels = 256;
constexpr double kSceneBlurDepthOfFields = 10;
constexpr double kSceneMaxDriftPixelsPerSecond = 1;
// stage.sem_from_stage_base: within these of the default cMf (x_F = x_c, y_F = -y_c, z_F = -z_c, origin on
// the axis at the working distance): metres in x, y and z, and degrees of rotation.
constexpr double kSceneMaxCmfOffset = 1e-3, kSceneMaxCmfDepthOffset = 100e-6, kSceneMaxCmfRotationDeg = 10;

// Reads a regular file of at most kMaxTextFileBytes (io/input_file.hpp). Every key of the main block is
// required (an empty value is refused, never read as a default); the optional keys have defaults. Throws
// semvs::Error with one line naming the file, the key and what was expected.
Scene loadScene(const std::string& path);
// Writes atomically (temporary file, then rename).
void saveScene(const Scene& scene, const std::string& path);

}  // namespace semvs
