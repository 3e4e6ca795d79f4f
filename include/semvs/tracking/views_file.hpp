#pragma once
// The views file (views.yaml, docs/model-tracking.md) of the CAD-model tracker: any number of cameras,
// each with its camera model (inline intrinsics and distortion, or a camera file) and its pose in a common
// world frame w, world_from_camera = [x, y, z, rx, ry, rz] (metres, degrees, R = Rz Ry Rx as
// core/pose.hpp's StagePose), and its image size:
//
//   cameras:
//     - name: left                  # optional, default camN; unique
//       model: parallel             # or perspective
//       image_size: [640, 480]
//       px: 1.5e5                   # pixels per metre (parallel) or pixels (perspective)
//       py: 1.5e5
//       u0: 319.5
//       v0: 239.5
//       distortion: {k: 0, skew: 0, s1: 0, s2: 0}   # optional, camera/distortion.hpp's terms
//       world_from_camera: [0, 0, 0.01, 180, 0, 0]
//     - camera_file: calib.yaml     # or a ViSP camera XML; relative to the views file
//       image_size: [640, 480]      # optional with a camera file that gives the size
//       world_from_camera: [...]
//
// Every error is one line naming the file and the key ("views.yaml: cameras[1].px: expected ...").

#include "semvs/camera/camera_model.hpp"
#include "semvs/tracking/model_tracker.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <functional>
#include <string>
#include <vector>

namespace semvs {

struct TrackingView {
  std::string name;
  CameraModel camera;       // validated; its width and height are the view's image size
  std::string camera_file;  // "" when the intrinsics are inline (resolved path otherwise)
  vpHomogeneousMatrix wMc;  // world_from_camera
};

struct ViewsFile {
  std::vector<TrackingView> views;
  // The tracker's cameras (cMw = wMc^-1) in file order.
  std::vector<TrackingCamera> trackingCameras() const;
};

// Reads a camera file for a view: (path, width, height) with 0 x 0 meaning the file's size; throws
// semvs::Error. The calibration module's loadCameraModel is the one the tool passes (tracking does not
// depend on calibration).
using CameraFileLoader = std::function<CameraModel(const std::string& path, unsigned width, unsigned height)>;

// Parses views.yaml text; `name` is the file named in errors and `base_dir` the directory camera files are
// relative to. A camera_file entry without a loader is refused. Throws semvs::Error.
ViewsFile parseViewsFile(const std::string& text, const std::string& name, const std::string& base_dir,
                         const CameraFileLoader& load_camera_file = nullptr);
// Reads and parses a views file (a regular text file, io/input_file.hpp's limits). Throws semvs::Error.
ViewsFile loadViewsFile(const std::string& path, const CameraFileLoader& load_camera_file = nullptr);

// The projection of a camera model as the tracker takes it.
TrackingCameraModel trackingCameraModel(const CameraModel& camera);

}  // namespace semvs
