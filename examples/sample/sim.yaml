# Config of the shipped sample recording (examples/sample/). Regenerate it with
#   cargo run --release -- simulate --config examples/sample/sim.yaml --out examples/sample
# Fields not given take the defaults documented in examples/sim.yaml.
seed: 3
scene: crowd-occlusions
persons: 2
frames: 3
fps: 10.0
note: bodyfuse shipped sample (2 people, clutter, robot arm, 3 Kinect-like cameras)
cameras:
  count: 3
clutter:
  background_objects: 4
  occluders: 2
  robot_arm: always
output:
  color_format: jpg        # keeps the sample a few MB (PNG colour with sensor noise is ~6x larger)
  points_stride: 4         # GT point files keep every 4th depth pixel in u and v (per-pixel truth is in depth_parts)
