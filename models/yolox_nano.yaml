# YOLOX-Nano (COCO, 80 classes): the default person detector. Licence/notice in yolox/.
# Spec format: see src/parse/spec.rs (DetectorSpec).
name: yolox_nano
model: yolox/yolox_nano.onnx
input:
  name: images
  layout: nchw            # [1, 3, 416, 416]
  colour: bgr
  size: { width: 416, height: 416 }
  resize: letterbox       # aspect kept, image at the top-left, padding 114 at the bottom/right
  pad_value: 114
  normalise: { scale: 1.0, mean: [0.0, 0.0, 0.0], std: [1.0, 1.0, 1.0] }   # raw 0..255
output:
  name: output            # [1, 3549, 85]: dx, dy, log w, log h, objectness, 80 class scores
  strides: [8, 16, 32]    # 52x52 + 26x26 + 13x13 cells, row-major per stride
  num_classes: 80
  person_class: 0
  objectness: true
  apply_sigmoid: false    # this export already applies the sigmoid to objectness and classes
  score_threshold: 0.3    # person score = objectness x class 0
  nms_iou: 0.45
  max_detections: 100
