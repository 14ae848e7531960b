# EXAMPLE spec (no model shipped): an ATR-trained parser (e.g. SCHP ATR), 18 classes, 512x512, NCHW.
# Clothing maps to the body part it covers; bags are not the body (background). Pants/skirt have
# no side (Pascal group name, written as the left part). Check the side convention of your export
# on one image (see lip.yaml).
name: atr
model: atr/atr.onnx
input:
  name: input
  layout: nchw
  colour: bgr
  size: { width: 512, height: 512 }
  resize: letterbox
  pad_value: 0
  normalise: { scale: 0.00392156862745098, mean: [0.406, 0.456, 0.485], std: [0.225, 0.224, 0.229] }
output:
  logits: output
  layout: nchw
  grid_alignment: centers
classes:
  - { name: background, part: background }
  - { name: hat, part: head }
  - { name: hair, part: head }
  - { name: sunglasses, part: head }
  - { name: upper_clothes, part: torso }
  - { name: skirt, part: upper_legs }
  - { name: pants, part: upper_legs }
  - { name: dress, part: torso }
  - { name: belt, part: torso }
  - { name: left_shoe, part: foot_left }
  - { name: right_shoe, part: foot_right }
  - { name: face, part: head }
  - { name: left_leg, part: lower_leg_left }
  - { name: right_leg, part: lower_leg_right }
  - { name: left_arm, part: lower_arm_left }
  - { name: right_arm, part: lower_arm_right }
  - { name: bag, part: background }
  - { name: scarf, part: torso }
