#pragma once
// A polyhedral CAD model in ViSP's .cao format (the format of vpMbTracker::loadCAOModel): a version line
// ("V1" or "V2"), the 3D points, the 3D lines (segments between two points), the faces given by lines and the
// faces given by points, then the cylinder and circle counts. '#' starts a comment. Only polyhedra are
// supported: cylinders, circles, nested load() calls and per-primitive options are refused with one line
// naming the file and the line.

#include <Eigen/Core>

#include <array>
#include <string>
#include <vector>

namespace semvs {

struct CaoModel {
  // A model edge: a segment between two points, with the faces on either side (-1: none, as a line given
  // alone in the file, which is tracked whenever it is in view and not hidden).
  struct Edge {
    int a = 0, b = 0;
    std::array<int, 2> faces{-1, -1};
  };

  std::vector<Eigen::Vector3d> points;  // object frame o, metres (the file's unit)
  // Each face as its points in order; the outward normal is (p1 - p0) x (p2 - p1), ViSP's convention.
  std::vector<std::vector<int>> faces;
  std::vector<Edge> edges;  // every distinct segment of the faces and of the lines, once

  // Outward unit normal of face f in the object frame (Newell's method, robust to collinear first points).
  Eigen::Vector3d faceNormal(int f) const;
  // Radius of the bounding sphere about the centroid of the points, metres.
  double radius() const;
};

// Parses .cao text; `name` is the file name used in errors ("cube.cao:12: ..."). Throws semvs::Error.
CaoModel parseCaoModel(const std::string& text, const std::string& name);
// Reads and parses a .cao file (a regular text file, io/input_file.hpp's limits). Throws semvs::Error.
CaoModel loadCaoModel(const std::string& path);

}  // namespace semvs
