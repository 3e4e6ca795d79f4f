# The default scene on the texture bank's low-contrast texture (grey-level std about 8; data/textures/README.md,
# "The texture bank"):
# another bank texture is named the same way, by its file and the pixel size the bank gives it.
# Keys: docs/scene-file.md. Stage poses: x, y, z in metres; rx, ry, rz in degrees (SmarPod convention).
sem:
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
  texture: ../textures/low_contrast.png
  texture_pixel_size: 240.0e-9
stage:
  initial_pose: [12.0e-6, -8.0e-6, 30.0e-6, 1.5, -1.0, 4.0]
  desired_pose: [0, 0, 0, 5.0, 0, 0]
