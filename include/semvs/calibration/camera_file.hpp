#pragma once
// The camera file a lab has, read into the library's CameraModel (docs/camera.md): semvs-calibrate's
// calib.yaml (calibration_io.hpp), a ViSP camera XML (vpXmlParserCamera's format), or the <camera> block of
// a ViSP model-based tracker configuration (what vpMbtXmlGenericParser reads, e.g. ViSP's mbt/cube.xml).

#include "semvs/calibration/calibration_io.hpp"
#include "semvs/camera/camera_model.hpp"

#include <string>

namespace semvs {

struct CameraFileOptions {
  // ViSP camera XML: the camera to read (ViSP's parser needs its name; semvs-calibrate writes "semvs").
  std::string camera_name = "semvs";
  // The image size the camera is wanted for; 0 x 0: the file's. A file for another size is refused, and a
  // file that gives no size (a tracker configuration, a ViSP XML without image_width) needs it.
  unsigned width = 0, height = 0;
  // ViSP camera XML: read the model with distortion (kud) when the file has one for the camera.
  bool visp_distortion = true;

  void validate() const;  // throws semvs::Error naming the bad field
};

// ViSP's kud model, u = u0 + px x (1 + kud (x^2 + y^2)) with x, y normalized, becomes semvs's radial term
// with k = kud / p^2, p = (px + py) / 2 (PerspectiveProjection::fromVisp); both agree exactly when px == py.
// A file whose two models differ by more than this anywhere on the image is refused.
constexpr double kVispKudMismatchPx = 0.01;

// calib.yaml's content as a CameraModel (parallel px, py in pixels per metre, perspective in pixels).
CameraModel cameraModelFrom(const CalibrationFile& file);

// Reads a camera file: XML (first character '<') as ViSP's, anything else as calib.yaml. Every failure is
// one semvs::Error line naming the file and what was expected. The model returned is validated.
CameraModel loadCameraModel(const std::string& path, const CameraFileOptions& options = {});

// loadCameraModel for an algorithm that works under parallel projection only (the servo's photometric law):
// a perspective camera is refused as a usage error (io/usage_error.hpp), one line naming the file and
// `needed_by`: "PATH: a perspective camera; NEEDED_BY needs the parallel model (an SEM at about 500x and
// above)".
CameraModel loadParallelCamera(const std::string& path, const std::string& needed_by,
                               const CameraFileOptions& options = {});

}  // namespace semvs
