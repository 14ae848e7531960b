image_width: 960
image_height: 540
camera_name: kinect2_head
camera_matrix:
  rows: 3
  cols: 3
  data: [540.0, 0, 479.5, 0, 540.0, 269.5, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.02, -0.03, 0.0, 0.0, 0.0]
