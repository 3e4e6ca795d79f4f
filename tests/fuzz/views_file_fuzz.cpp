// Fuzzes loadViewsFile (src/tracking/views_file.cpp), the cameras of semvs-track-model, with the camera-file
// reader the tool passes (loadCameraModel; a seed names the corpus's calib.yaml). A bad file must be refused
// with semvs::Error in one line naming the file; a file that loads must give validated cameras whose poses
// are rigid transforms.
#include "fuzz_support.hpp"

#include "semvs/calibration/camera_file.hpp"
#include "semvs/core/status.hpp"
#include "semvs/tracking/views_file.hpp"

#include <cmath>

namespace {

void checkLoaded(const semvs::ViewsFile& file) {
  for (const semvs::TrackingView& view : file.views) {
    view.camera.validate();
    const vpRotationMatrix R = view.wMc.getRotationMatrix();
    if (!R.isARotationMatrix(1e-6)) __builtin_trap();
  }
  if (file.trackingCameras().size() != file.views.size()) __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const bool camera_made = [] {
    const std::string calib =
        "model: parallel\nimage_size: [1024, 768]\npx: 8970620\npy: 8970020\npx_unit: pixels per metre\n"
        "u0: 512\nv0: 384\ndistortion:\n  model: full\n  k: 1.2e-9\n  skew: 0.0001\n  s1: 2.0e-7\n"
        "  s2: -1.0e-7\nrms_px: 0.155\nmagnification: 1000\n";
    return !semvs::fuzz::writeInput(reinterpret_cast<const std::uint8_t*>(calib.data()), calib.size(),
                                    "calib.yaml")
                .empty();
  }();
  (void)camera_made;
  const std::string path = semvs::fuzz::writeInput(data, size, "views.yaml");
  const semvs::CameraFileLoader loader = [](const std::string& camera_path, unsigned width, unsigned height) {
    semvs::CameraFileOptions options;
    options.width = width;
    options.height = height;
    return semvs::loadCameraModel(camera_path, options);
  };
  try {
    checkLoaded(semvs::loadViewsFile(path, loader));
  } catch (const semvs::Error& e) {
    semvs::fuzz::checkRefusal(e.what(), path);
  }
  return 0;
}
