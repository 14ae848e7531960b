# EXAMPLE spec (no model shipped): an SCHP (Self-Correction Human Parsing) Pascal-Person-Part
# export, 7 classes, 512x512, NCHW. Put your export at models/schp/schp_pascal.onnx (or edit `model`)
# and run `bodyfuse parse img.jpg --out out --spec models/schp_pascal.yaml`.
# SCHP reads images with OpenCV (BGR) and normalises with the ImageNet mean/std in BGR order.
# Its reference pre-processing centres the person with an affine warp; here the image is
# letterboxed at the top-left, which is equivalent for a whole-image crop up to the padding side.
# Pascal-Person-Part has no left/right: limbs use the group names and are written as the *left*
# canonical part (parts::PascalPart::canonical_left); fusion resolves the side in 3D.
# Expect about 0.6 s per frame on 2 CPU threads (ResNet-101): offline use, or the CUDA feature.
name: schp_pascal_person_part
model: schp/schp_pascal.onnx
input:
  name: input
  layout: nchw
  colour: bgr
  size: { width: 512, height: 512 }
  resize: letterbox
  pad_value: 0
  normalise: { scale: 0.00392156862745098, mean: [0.406, 0.456, 0.485], std: [0.225, 0.224, 0.229] }
output:
  logits: output          # [1, 7, h, w] (SCHP upsamples to the input size; any h, w works)
  layout: nchw
  grid_alignment: centers
classes:
  - { name: background, part: background }
  - { name: head, part: head }
  - { name: torso, part: torso }
  - { name: upper_arms, part: upper_arms }
  - { name: lower_arms, part: lower_arms }
  - { name: upper_legs, part: upper_legs }
  - { name: lower_legs, part: lower_legs }
