# semvs-calibrate output; docs/calibration.md
model: perspective
image_size: [640, 480]
px: 552.477
py: 544.807
px_unit: pixels
u0: 308.732
v0: 245.815
distortion:
  model: none
  k: 0
  skew: 0
  s1: 0
  s2: 0
rms_px: 0.28886
visp_xml: calib.xml
