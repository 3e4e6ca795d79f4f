#pragma once
// The scene file of docs/scene-file.md's example, its texture "tex.png" beside it: the base the scene tests
// edit one key of.

namespace semvs::test {

inline constexpr const char* kExampleScene = R"(sem:
  image_size: [1024, 768]
  magnification: 1000
  px_per_m_per_mag: 8970
  working_distance: 5.0e-3
  aperture: 30.0e-6
  screen_pixel: 1.0e-4
  scan_speed: 2
  projection: parallel
  seed: 1
sample:
  texture: tex.png
  texture_pixel_size: 20.0e-9
stage:
  initial_pose: [1.0e-6, 0, 30.0e-6, 0.5, 0, 3]
  desired_pose: [0, 0, 0, 5, 0, 0]
)";

}  // namespace semvs::test
