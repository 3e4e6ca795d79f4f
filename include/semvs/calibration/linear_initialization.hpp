#pragma once
// Linear starts for the calibration's non-linear refinement (docs/calibration.md).
//   Perspective: Zhang (2000) from the plane-to-image homographies, with zero skew; if that is not
//     positive definite, the same with the principal point at the image centre.
//   Parallel: each view's plane-to-image affine map u = A [X, Y] + b gives S = A A^T = w - q q^T with
//     w = K K^T and q = K (the in-plane part of the pattern normal); so det(w - S) = 0 for every view, one
//     equation per view on the 2 (or, with skew, 3) unknowns of w: K from >= 3 views. Each view's rotation
//     then follows up to the mirror D R D (D = diag(1, 1, -1)) that an orthographic view cannot tell apart.
// Object points are in any length unit; the poses come back in the same unit.

#include <visp3/core/vpHomogeneousMatrix.h>

#include <Eigen/Core>

#include <array>
#include <string>
#include <vector>

namespace semvs {

struct LinearCalibration {
  bool ok = false;
  std::string message;  // what was found, or why it failed
  double px = 0, py = 0, u0 = 0, v0 = 0;
  double skew = 0;                       // parallel with skew: the distortion's gamma (u += gamma * b)
  std::vector<vpHomogeneousMatrix> cMo;  // one per view given
};

// Homography from (X, Y) of points on z = 0 to pixels (normalized DLT); H(2, 2) scaled to 1.
Eigen::Matrix3d estimateHomography(const std::vector<Eigen::Vector3d>& oX,
                                   const std::vector<Eigen::Vector2d>& uv);
// Affine map [u, v] = M [X, Y, 1] by least squares.
Eigen::Matrix<double, 2, 3> estimateAffine(const std::vector<Eigen::Vector3d>& oX,
                                           const std::vector<Eigen::Vector2d>& uv);

// Zhang's method; u0, v0 start at the image centre (cx, cy) if the free-principal-point solution fails.
LinearCalibration linearPerspective(const std::vector<Eigen::Vector3d>& oX,
                                    const std::vector<std::vector<Eigen::Vector2d>>& views, double cx,
                                    double cy);

// The two rotations whose top-left 2x2 block is closest to N (singular values clamped to <= 1), the
// second being the mirror D R D of the first.
std::array<Eigen::Matrix3d, 2> orthographicRotations(const Eigen::Matrix2d& N);

struct ParallelBranchRule {
  // One approximate pose per view, or empty; see CalibrationOptions.
  std::vector<vpHomogeneousMatrix> approximate_poses;
  Eigen::Vector2d tilt_direction_hint{0.0, -1.0};
};

// Affine camera with u0, v0 fixed at (cx, cy); with_skew adds the upper-triangular term of K.
LinearCalibration linearParallel(const std::vector<Eigen::Vector3d>& oX,
                                 const std::vector<std::vector<Eigen::Vector2d>>& views, double cx, double cy,
                                 bool with_skew, const ParallelBranchRule& rule);

}  // namespace semvs
