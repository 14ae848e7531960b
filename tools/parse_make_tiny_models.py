#!/usr/bin/env python3
"""Makes the tiny ONNX models that tests/parse.rs uses to check the spec adapter's layouts exactly.

Each model has an `echo` output (the input tensor unchanged, so a test can compare the adapter's
input tensor element by element) and part logits computed by a 1x1 convolution:
  class 0 (background) = 0.0 (a constant), class 1 = input channel 0, class 2 = channel 1, class 3 = channel 2,
so the argmax is the input channel with the largest normalised value (if it is above 0).
- tiny_nchw.onnx: input `pixels` float32 [1, 3, 6, 8] (fixed), outputs `echo` [1,3,6,8], `logits` [1,4,6,8].
- tiny_nhwc.onnx: input `image` float32 [1, h, w, 3] (dynamic), outputs `echo` [1,h,w,3],
  `logits` [1,h,w,4] (NHWC) and `person` [1,h,w,1] = channel 0 + channel 1 + channel 2 (a person logit).
Run: python3 tools/parse_make_tiny_models.py  (needs `pip install onnx numpy`); writes tests/data/parse/.
"""
import os
import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "data", "parse")

W_CLS = np.zeros((4, 3, 1, 1), np.float32)
for c in range(3):
    W_CLS[c + 1, c, 0, 0] = 1.0
B_CLS = np.zeros(4, np.float32)
W_PERSON = np.ones((1, 3, 1, 1), np.float32)


def save(graph, name):
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], producer_name="bodyfuse-tools")
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, os.path.join(OUT, name))
    print("wrote", name, os.path.getsize(os.path.join(OUT, name)), "bytes")


def nchw():
    x = helper.make_tensor_value_info("pixels", TensorProto.FLOAT, [1, 3, 6, 8])
    echo = helper.make_tensor_value_info("echo", TensorProto.FLOAT, [1, 3, 6, 8])
    logits = helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, 4, 6, 8])
    nodes = [
        helper.make_node("Identity", ["pixels"], ["echo"]),
        helper.make_node("Conv", ["pixels", "w_cls", "b_cls"], ["logits"]),
    ]
    inits = [numpy_helper.from_array(W_CLS, "w_cls"), numpy_helper.from_array(B_CLS, "b_cls")]
    save(helper.make_graph(nodes, "tiny_nchw", [x], [echo, logits], inits), "tiny_nchw.onnx")


def nhwc():
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, "h", "w", 3])
    echo = helper.make_tensor_value_info("echo", TensorProto.FLOAT, [1, "h", "w", 3])
    logits = helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, "h", "w", 4])
    person = helper.make_tensor_value_info("person", TensorProto.FLOAT, [1, "h", "w", 1])
    nodes = [
        helper.make_node("Identity", ["image"], ["echo"]),
        helper.make_node("Transpose", ["image"], ["x_nchw"], perm=[0, 3, 1, 2]),
        helper.make_node("Conv", ["x_nchw", "w_cls", "b_cls"], ["logits_nchw"]),
        helper.make_node("Transpose", ["logits_nchw"], ["logits"], perm=[0, 2, 3, 1]),
        helper.make_node("Conv", ["x_nchw", "w_person"], ["person_nchw"]),
        helper.make_node("Transpose", ["person_nchw"], ["person"], perm=[0, 2, 3, 1]),
    ]
    inits = [
        numpy_helper.from_array(W_CLS, "w_cls"),
        numpy_helper.from_array(B_CLS, "b_cls"),
        numpy_helper.from_array(W_PERSON, "w_person"),
    ]
    save(helper.make_graph(nodes, "tiny_nhwc", [x], [echo, logits, person], inits), "tiny_nhwc.onnx")


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    nchw()
    nhwc()
