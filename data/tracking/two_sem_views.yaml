# Two parallel (telecentric) SEM views of the part, their optical axes 45 deg from the vertical on either
# side, 90 deg apart; 0.15 px/um on 640 x 480 images. world_from_camera: x, y, z (m), rx, ry, rz (deg),
# R = Rz Ry Rx; the cameras look at the origin of the world frame from 10 mm.
cameras:
  - name: left
    model: parallel
    image_size: [640, 480]
    px: 1.5e5
    py: 1.5e5
    u0: 320
    v0: 240
    world_from_camera: [0.007071068, 0, 0.007071068, 135, 0, -90]
  - name: right
    model: parallel
    image_size: [640, 480]
    px: 1.5e5
    py: 1.5e5
    u0: 320
    v0: 240
    world_from_camera: [-0.007071068, 0, 0.007071068, 135, 0, 90]
