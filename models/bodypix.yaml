# BodyPix 2.0 MobileNetV1 0.50, output stride 16: the default human parser.
# Spec format: see src/parse/spec.rs (every field documented there); unknown fields are errors.
# Input tensor value = (pixel * scale - mean) / std, here x / 127.5 - 1 (RGB, [-1, 1]).
name: bodypix_mobilenet_v1_050_stride16
model: bodypix/bodypix_mobilenet_v1_050_stride16.onnx   # relative to this file; licence in bodypix/
input:
  name: input
  layout: nhwc            # [1, H, W, 3]
  colour: rgb
  # Each side 16k + 1, longer side about 481 px: 640x480 -> 481x353, 1920x1080 -> 481x273.
  size: { long_side: 481, stride: 16, offset: 1 }
  resize: stretch
  normalise: { scale: 0.00784313725490196, mean: [1.0, 1.0, 1.0], std: [1.0, 1.0, 1.0] }
output:
  logits: part_heatmaps   # [1, h, w, 24] part logits
  layout: nhwc
  grid_alignment: corners # a 16k+1 input gives a k+1 grid whose cell i sits on input pixel 16 i
  person: { name: segments, channel: 0, threshold: 0.5 }   # sigmoid(logit) > 0.5 = person
# Channel order of part_heatmaps; "left" is the person's own left. Front/back merge into one part.
classes:
  - { name: left_face, part: head }
  - { name: right_face, part: head }
  - { name: left_upper_arm_front, part: upper_arm_left }
  - { name: left_upper_arm_back, part: upper_arm_left }
  - { name: right_upper_arm_front, part: upper_arm_right }
  - { name: right_upper_arm_back, part: upper_arm_right }
  - { name: left_lower_arm_front, part: lower_arm_left }
  - { name: left_lower_arm_back, part: lower_arm_left }
  - { name: right_lower_arm_front, part: lower_arm_right }
  - { name: right_lower_arm_back, part: lower_arm_right }
  - { name: left_hand, part: hand_left }
  - { name: right_hand, part: hand_right }
  - { name: torso_front, part: torso }
  - { name: torso_back, part: torso }
  - { name: left_upper_leg_front, part: upper_leg_left }
  - { name: left_upper_leg_back, part: upper_leg_left }
  - { name: right_upper_leg_front, part: upper_leg_right }
  - { name: right_upper_leg_back, part: upper_leg_right }
  - { name: left_lower_leg_front, part: lower_leg_left }
  - { name: left_lower_leg_back, part: lower_leg_left }
  - { name: right_lower_leg_front, part: lower_leg_right }
  - { name: right_lower_leg_back, part: lower_leg_right }
  - { name: left_feet, part: foot_left }
  - { name: right_feet, part: foot_right }
