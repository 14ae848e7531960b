#!/usr/bin/env python3
"""Rewrites an ONNX file without the graph inputs that are also initializers (the BodyPix export lists
all 73 weights as inputs, which makes ONNX Runtime skip constant folding). The computation is unchanged;
the script checks the outputs match the original on a random input when onnxruntime is importable.
Usage: python3 tools/parse_strip_initializer_inputs.py IN.onnx OUT.onnx
Made models/bodypix/bodypix_mobilenet_v1_050_stride16.onnx from MobileNetV1-x050-stride16.onnx."""
import sys
import numpy as np
import onnx

src, dst = sys.argv[1], sys.argv[2]
m = onnx.load(src)
inits = {i.name for i in m.graph.initializer}
keep = [i for i in m.graph.input if i.name not in inits]
print(f"{src}: {len(m.graph.input)} graph inputs, {len(keep)} after removing initializers")
del m.graph.input[:]
m.graph.input.extend(keep)
onnx.save(m, dst)
try:
    import onnxruntime as ort
except ImportError:
    sys.exit(0)
a, b = ort.InferenceSession(src), ort.InferenceSession(dst)
feed = {}
for i in a.get_inputs():
    shape = [d if isinstance(d, int) else 33 for d in i.shape]
    feed[i.name] = np.random.default_rng(0).uniform(-1, 1, shape).astype(np.float32)
for x, y, o in zip(a.run(None, feed), b.run(None, feed), a.get_outputs()):
    print(f"  {o.name}: max |diff| = {np.abs(x - y).max():.3g}")
