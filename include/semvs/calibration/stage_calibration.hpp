#pragma once
// Stage-to-SEM calibration (docs/stage-calibration.md): the pose cMf of the stage base F in the SEM frame c,
// from views of a planar pattern carried by the stage through known poses, seen by a calibrated parallel
// camera. The eye-to-hand relation cMo_i = cMf FMp_i pMo (the pattern o rides on the platform p) is solved
// for cMf and pMo at once by bundle adjustment over every detected corner of every view.
//
// Under parallel projection the depth of a view is not seen: moving the SEM frame along its optical axis
// changes no image. So cMf's z translation is not estimated from the images; it is set from one depth
// measurement, the depth of the pattern's plane on the optical axis in a reference view (e.g. the working
// distance at which an autofocus finds the pattern sharp).
//
// The start of the refinement needs no approximate pose: the views that differ from the reference view by
// a pure stage translation t give the image shifts diag(px, py) P R_cf t (P the first two rows), which is
// linear in the first two rows of R_cf, and the third row is their cross product. That also removes the
// mirror ambiguity of a single orthographic view.

#include "semvs/camera/camera_model.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <Eigen/Core>

#include <array>
#include <string>
#include <vector>

namespace semvs {

struct StageCalibrationView {
  vpHomogeneousMatrix FMp;              // platform in the stage base at this view (the stage's pose)
  std::vector<Eigen::Vector2d> points;  // pixels, one per object point, in the same order
};

struct StageCalibrationProblem {
  CameraModel camera;                          // parallel
  std::vector<Eigen::Vector3d> object_points;  // metres, in the pattern frame o (z = 0 for a plane)
  std::vector<StageCalibrationView> views;
  int reference_view = 0;          // the view the depth was measured in
  double reference_depth = 0;      // metres: cZ of the pattern plane on the optical axis in that view
  double reference_depth_std = 0;  // metres: its standard deviation (reported as the std of cMf's z)
};

struct StageCalibrationOptions {
  int max_iterations = 100;                // Levenberg-Marquardt iterations
  double min_translation = 1e-6;           // metres: a pure-translation view nearer than this is not used
  double rotation_equal_tolerance = 1e-9;  // radians: a view with the reference's rotation (pure translation)
  void validate() const;                   // throws semvs::Error naming the bad field
};

struct StageCalibrationResult {
  vpHomogeneousMatrix cMf;  // stage base in the SEM frame
  vpHomogeneousMatrix pMo;  // pattern in the platform frame
  // Standard deviations of cMf as the stage pose convention [x, y, z, rx, ry, rz] (metres, degrees;
  // R = Rz Ry Rx): from the covariance of the solution scaled by the residual variance; z is the depth
  // measurement's.
  std::array<double, 6> cMf_std{};
  double rms_px = 0;  // over every point of every view
  std::vector<double> view_rms_px;
  int views = 0;
  int translation_views = 0;  // pure-translation views used for the start
  int iterations = 0;
  std::string message;  // how it went (the branch chosen, the solver's termination)
};

// Throws semvs::Error (one line) on a perspective camera, fewer than 4 views, views whose point count is
// not the object points', fewer than 3 independent pure translations from the reference view, or a
// reference view out of range.
StageCalibrationResult calibrateStage(const StageCalibrationProblem& problem,
                                      const StageCalibrationOptions& options = {});

// The pose of a planar pattern (z = 0) in one parallel view with a known camera: the rotation and the x-y
// translation (cZ of the origin is not seen: 0), from the plane-to-image affine map
// (linear_initialization.hpp). The two are the rotations an orthographic view cannot tell apart (the second
// is the mirror D R D, D = diag(1, 1, -1)).
std::array<vpHomogeneousMatrix, 2> parallelViewPoses(const CameraModel& camera,
                                                     const std::vector<Eigen::Vector3d>& object_points,
                                                     const std::vector<Eigen::Vector2d>& points);

}  // namespace semvs
