# EXAMPLE spec (no model shipped): a LIP-trained parser (e.g. SCHP LIP), 20 classes, 473x473, NCHW.
# LIP labels clothing as well as body parts; clothing maps to the body part it covers. Classes
# without a side (gloves, socks, pants, skirt) use Pascal group names (written as the left part).
# LIP's arm/leg/shoe classes carry a side: check on one image of your export that "left" is the
# person's own left (swap the pairs below if your export uses the viewer's left).
name: lip
model: lip/lip.onnx
input:
  name: input
  layout: nchw
  colour: bgr
  size: { width: 473, height: 473 }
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
  - { name: glove, part: lower_arms }
  - { name: sunglasses, part: head }
  - { name: upper_clothes, part: torso }
  - { name: dress, part: torso }
  - { name: coat, part: torso }
  - { name: socks, part: lower_legs }
  - { name: pants, part: upper_legs }
  - { name: jumpsuits, part: torso }
  - { name: scarf, part: torso }
  - { name: skirt, part: upper_legs }
  - { name: face, part: head }
  - { name: left_arm, part: lower_arm_left }
  - { name: right_arm, part: lower_arm_right }
  - { name: left_leg, part: lower_leg_left }
  - { name: right_leg, part: lower_leg_right }
  - { name: left_shoe, part: foot_left }
  - { name: right_shoe, part: foot_right }
