# Auto generated file.
calibration_id: 1497367376
# Poses w.r.t. the "world" reference frame
poses:
  kinect2_head:
    translation:
      x: 0.0
      y: -2.5
      z: 1.2
    rotation:
      x: -0.7071067811865476
      y: 0.0
      z: 0.0
      w: 0.7071067811865476
  realsense_left:
    translation:
      x: -2.5
      y: 0.0
      z: 1.2
    rotation:
      x: -0.5
      y: 0.5
      z: -0.5
      w: 0.5
