// Fuzzes loadCameraModel (src/calibration/camera_file.cpp), the reader of the camera file a lab gives the
// tools (`semvs-servo --camera`): calib.yaml, a ViSP camera XML or a ViSP tracker configuration, chosen by
// the first character. A bad file must be refused with semvs::Error; a file that loads must give a model that
// validates, whose level-1 model validates too, and whose projection of the image centre's back-projection
// comes back to the centre (within a pixel: the distortion is inverted numerically).
#include "fuzz_support.hpp"

#include "semvs/calibration/camera_file.hpp"
#include "semvs/core/status.hpp"

#include <cmath>

namespace {

void checkLoaded(const semvs::CameraModel& camera) {
  camera.validate();
  camera.atLevel(1).validate();
  const Eigen::Vector2d centre(camera.u0, camera.v0);
  const Eigen::Vector2d m = camera.backProject(centre);
  if (!std::isfinite(m.x()) || !std::isfinite(m.y())) return;  // a distortion that does not invert there
  const Eigen::Vector3d cX(m.x(), m.y(), 1.0);
  const Eigen::Vector2d back = camera.project(cX);
  if (std::isfinite(back.x()) && (back - centre).norm() > 1.0 + 1e-6 * centre.norm()) __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = semvs::fuzz::writeInput(data, size, "camera.file");
  semvs::CameraFileOptions sized;
  sized.width = 640;
  sized.height = 480;
  for (const semvs::CameraFileOptions& options : {semvs::CameraFileOptions{}, sized}) {
    try {
      checkLoaded(semvs::loadCameraModel(path, options));
    } catch (const semvs::Error& e) {
      semvs::fuzz::checkRefusal(e.what(), path);
    }
  }
  return 0;
}
