# bodyfuse simulate: the documented default configuration (identical to SimConfig::default()).
# Every field is optional; unknown fields are an error. Flags override: --seed --persons
# --cameras --frames --scene --noise-seed. World frame: floor z = 0, z up, origin at the scene centre, metres.

seed: 0                    # every random choice (same seed + config = identical recording)
noise_seed: null           # sensor noise only; null = seed (another value: the same scene, fresh noise)
scene: simple              # simple | occlusions | crowd | crowd-occlusions (seed 003's scene types)
persons: null              # 1..4; null = 1 for simple/occlusions, 3 for the crowd scenes
frames: 4                  # 1..1000
fps: 30.0                  # frame rate: motion and timestamps follow it
note: bodyfuse simulated recording   # free text for recording.yaml

cameras:
  count: 3                 # RGB-D cameras (1..10), evenly spread in azimuth around the scene
  distance_m: [2.6, 3.4]   # horizontal distance from the scene centre, sampled in [min, max]
  height_m: [1.7, 2.3]     # camera height above the floor, sampled in [min, max]
  look_at_height_m: 0.9    # every camera looks at the scene centre at this height...
  look_at_jitter_m: 0.15   # ...plus a random offset up to this much per axis
  azimuth_jitter_deg: 12.0 # random azimuth jitter around the even spacing
  color:                   # colour sensor (intrinsics jittered a little per camera)
    width: 640
    height: 480
    hfov_deg: 62.0
    distortion: [0.06, -0.12, 0.0005, -0.0004, 0.03]   # OpenCV k1 k2 p1 p2 k3 (±10 % per camera)
  depth:                   # the separate depth (IR) camera, Kinect v2-like
    width: 512
    height: 424
    hfov_deg: 70.6
    distortion: [0.09, -0.25, 0.0, 0.0, 0.09]
  depth_offset_m: [-0.052, 0.0, 0.0]    # depth camera position in the colour camera's optical frame
  depth_rotation_deg: [0.3, -0.4, 0.2]  # small depth-vs-colour rotation (about x, y, z; scaled 0.5..1 per camera)
  depth_units_per_m: 1000.0             # uint16 depth units per metre (1000 = mm)
  min_depth_m: 0.5                      # nearer surfaces read 0
  max_depth_m: 4.5                      # farther surfaces read 0
  color_supersample: 2                  # colour anti-aliasing: samples per pixel side (1..4)

people:
  body_model: models/anny/anny.npz      # SMPL-X-layout npz; relative: cwd, then the repository root
  poses: [standing, walking, reaching, arms_crossed, crouching]   # drawn per person
  height_m: [1.55, 1.95]   # adult statures: shapes outside are re-drawn
  shape_sigma: 0.8         # σ of the shape coefficients after the first (size/age) one
  girth_scale: [0.94, 1.08]  # per-limb/torso girth outside the model's linear shape space ([1, 1] = off)
  placement_radius_m: 0.9  # people stand within this radius of the centre
  min_separation_m: 0.55   # the second person stands this close (+0..25 cm) to the first
  motion: true             # walkers walk (on a circle), everyone's pose varies smoothly
  walk_speed_mps: 0.5
  clothing:                # offset surface along the body's normals; ground truth stays the naked body
    enabled: true
    arm_offset_m: [0.002, 0.008]    # sleeves
    torso_offset_m: [0.01, 0.04]    # loose shirt
    leg_offset_m: [0.01, 0.04]      # trousers
    hair_volume_m: [0.01, 0.04]     # hair on top/back of the head
    shoe_offset_m: 0.008

clutter:
  background_objects: 4    # boxes, tables, cylinders, shelves at the room's edge (0..20)
  occluders: 3             # between people and cameras, in the scenes with occlusions (0..10)
  robot_arm: with_occluders   # never | with_occluders | always: an articulated 4-joint arm near the people

depth_noise:               # Kinect-like error model; enabled: false = exact depth rounded to units
  enabled: true
  axial_sigma_base_m: 0.0012              # σ(z) = a + b (z - 0.4)² + c θ²/(π/2 - θ)²  (Nguyen et al. 2012)
  axial_sigma_quadratic_per_m: 0.0019     # b
  axial_sigma_angle_m: 0.0001             # c (θ = incidence angle)
  edge_relative_jump: 0.04                # a neighbour this much (× z) nearer/farther = a depth edge
  flying_pixel_prob: 0.35                 # edge pixel → depth between the two surfaces
  edge_dropout_prob: 0.3                  # edge pixel → no return
  min_signal: 0.004                       # IR reflectivity · cos(incidence) / z² below this: no return
  full_signal: 0.012                      # above this: always a return (linear in between)
  random_dropout_prob: 0.001

color_noise:
  sigma: 1.5               # Gaussian read noise, 8-bit levels
  vignetting: 0.15         # brightness loss at the corners

output:
  color_format: png        # png | jpg (jpg: OpenCV quality 95, ~1/6 of the size)
  points_stride: 1         # ground_truth/frames/*_points.ply keeps every k-th depth pixel in u and v
