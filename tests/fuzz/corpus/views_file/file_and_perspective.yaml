cameras:
  - camera_file: calib.yaml
    world_from_camera: [0, 0, 0.01, 180, 0, 0]
  - model: perspective
    image_size: [320, 240]
    px: 800
    py: 800
    u0: 160
    v0: 120
    distortion: {k: 0.1, skew: 0, s1: 0, s2: 0}
    world_from_camera: [0.01, 0, 0, 0, 90, 0]
