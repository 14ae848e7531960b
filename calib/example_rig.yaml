# Example bodyfuse rig: three RGB-D cameras around a 4 m x 4 m capture area.
# Frames: OpenCV optical frames (x right, y down, z forward), metres, radians.
# World frame: floor plane z = 0, z up. `world_from_camera` is the pose of each COLOUR
# camera's optical frame in the world (p_world = R * p_cam + t), rotation row-major.
world_frame: "floor, z up, origin at the centre of the capture area"
world_up: [0, 0, 1]      # the world's up direction (optional; default z up)
cameras:
  # A registered RGB-D camera (depth already in colour pixels, e.g. RealSense aligned depth).
  - id: front
    color: { width: 640, height: 480, fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5 }
    depth_units_per_m: 1000.0
    world_from_camera:
      # at (0, -2.5, 1.2), looking along +y (towards the centre), image down = world -z
      rotation: [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]
      translation: [0.0, -2.5, 1.2]
  # A Kinect v2-like camera: 1920x1080 colour with lens distortion and a separate 512x424
  # depth camera 52 mm to the side of the colour camera.
  - id: left
    color:
      width: 1920
      height: 1080
      fx: 1060.0
      fy: 1060.0
      cx: 959.5
      cy: 539.5
      distortion: { model: plumb_bob, coeffs: [0.045, -0.06, 0.0005, -0.0003, 0.01] }
    depth:
      intrinsics:
        width: 512
        height: 424
        fx: 365.0
        fy: 365.0
        cx: 255.5
        cy: 211.5
        distortion: { model: plumb_bob, coeffs: [0.09, -0.27, 0.0, 0.0, 0.09] }
      # maps depth-camera coordinates to colour-camera coordinates
      color_from_depth:
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        translation: [0.052, 0.0, 0.0]
    depth_units_per_m: 1000.0
    world_from_camera:
      # at (-2.5, 0, 1.2), looking along +x
      rotation: [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
      translation: [-2.5, 0.0, 1.2]
  # A lower-resolution camera with 0.1 mm depth units.
  - id: right
    color: { width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5 }
    depth_units_per_m: 10000.0
    world_from_camera:
      # at (2.5, 0, 1.2), looking along -x
      rotation: [[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
      translation: [2.5, 0.0, 1.2]
