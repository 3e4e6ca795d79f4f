# semvs-calibrate output; docs/calibration.md
model: parallel
image_size: [1024, 768]
px: 8970620
py: 8970020
px_unit: pixels per metre
u0: 512
v0: 384
distortion:
  model: full
  k: 1.2e-9
  skew: 0.0001
  s1: 2.0e-7
  s2: -1.0e-7
rms_px: 0.155
magnification: 1000
