#pragma once
// The velocity of a tracked point during one frame's scan, from its positions at the frames' mid-scan
// times (the planar tracker's scan model needs it: at a 5-deg tilt 1 um/s of velocity error reads as 1.7
// deg of tilt at 1000x). Two models of the motion:
//  - smooth: the slope at the frame of a cubic through the positions (a path moved continuously);
//  - steps: the velocity is constant from one frame's scan start to the next's, as a stage commanded once a
//    frame moves (devices/sample_motion.hpp, a servo), and follows a quadratic in time from step to step. A
//    position is then the integral of the steps, linear in the quadratic's coefficients. The slope of a
//    smooth path through such positions reads the mean velocity about the frame, not the frame's own step:
//    0.45 % off on a 6 s sine at 0.22 s a frame.

#include <Eigen/Core>

#include <vector>

namespace semvs {

// The positions of a point (metres, 2D) at mid-scan times, the frames' scan starts, and whether the
// first frame was scanned at rest (its step is then 0: a motion that starts after it is a step). A
// position that is not finite (a lost frame) is left out.
struct PositionTrack {
  std::vector<double> mids, starts;
  std::vector<Eigen::Vector2d> positions;
  bool first_at_rest = false;
  // The stage's linear acceleration limit, m/s^2: a step from v to v' ramps there for |v' - v| / a, and the
  // point falls behind an instantaneous step by (v' - v) |v' - v| / (2 a) (a step from rest to 20 um/s at
  // 1e-2 m/s^2: 20 nm, which reads as 0.18 um/s over half a 0.22 s frame). 0: instantaneous steps.
  double max_acceleration = 0;
};

// The slope at frame j of the least-squares polynomial through the positions of frames first..last (a
// cubic at most, of degree n - 2 for n positions); nan if fewer than three positions are finite.
Eigen::Vector2d smoothPathVelocity(const PositionTrack& track, int j, int first, int last);

// Frame j's velocity step from the positions of frames first..last (a quadratic in time at most, of degree
// n - 1 for n positions other than j's); nan if fewer than two besides j's are finite. Frame j's position
// and starts up to frame last are needed. With max_acceleration the ramps' lag is taken out of the
// positions from the steps fitted, and the fit repeated (it is small: two passes).
Eigen::Vector2d stepVelocity(const PositionTrack& track, int j, int first, int last);

}  // namespace semvs
