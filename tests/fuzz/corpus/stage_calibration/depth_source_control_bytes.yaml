# semvs-calibrate-stage output; docs/stion.md
sem_from_stage_base: [1.0e-6, -2.0e-6, 0.005, 180, 0.5, -0.25]
sem_from_stage_base_std: [160e-8, 2.0e-8, 3.0e-7, 0.004, 0.005, 0.003]
units: metres, degrees; R = Rz Ry Rx
views: 12
rms_px: 0.12
depth_source: autof [1.0‹‹‹‹‹‹ocus
