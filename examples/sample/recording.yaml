frames: 3
fps: 10
note: "bodyfuse shipped sample (2 people, clutter, robot arm, 3 Kinect-like cameras) (bodyfuse simulate: scene crowd-occlusions, seed 3, 2 person(s), 3 camera(s))"
