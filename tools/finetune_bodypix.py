#!/usr/bin/env python3
"""Fine-tunes the shipped BodyPix parser on a `bodyfuse pseudolabel` training set (dev-only).

    .pytrain/bin/python tools/finetune_bodypix.py --data out/pl-a [--data out/pl-b ...] \
        --out out/bodypix-ft [--epochs 3] [--lr 1e-4] [--val-fraction 0.2]

What it does:
1. Loads the parser spec (models/bodypix.yaml) and its ONNX graph, and rebuilds the graph as a
   PyTorch module (`OnnxNet`: a small interpreter for the ops BodyPix uses, with ONNX's
   SAME_UPPER padding), checked against ONNX Runtime on a random input.
2. Reads the training set's manifest: each colour image is resized to the parser's input size
   exactly as bodyfuse does (stretch, sides 16k + 1), its canonical part labels by nearest
   neighbour; 255 = ignore.
3. Trains every convolution with Adam on the marginal cross-entropy of the canonical labels:
   p(background) = 1 - sigmoid(segment logit), p(part c) = sigmoid(segment logit) * sum of the
   softmax of the 24 BodyPix part logits whose class maps to c in the spec (front/back and the
   two face halves share one canonical part). Logits are upsampled to the input with corner
   alignment, as bodyfuse decodes them.
4. Writes the trained weights back into a copy of the original ONNX file (same graph, same
   input/output names, so the same spec runs it), a spec YAML pointing at it, and a report
   (loss and pixel mIoU on the held-out images before and after).

Needs PyTorch, onnx, onnxruntime, numpy, pillow, pyyaml (tools/train_setup.sh installs them into
.pytrain/). The product itself never needs Python.
"""

import argparse
import json
import math
import random
import re
import sys
import time
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
import torch.nn.functional as F
import yaml
from onnx import numpy_helper
from PIL import Image

REPO = Path(__file__).resolve().parent.parent


# ---------------------------------------------------------------- the network
def _attrs(node):
    return {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}


def _same_upper_pad(x, kernel, stride, dilation):
    """ONNX SAME_UPPER: output = ceil(input / stride), the odd padding pixel at the end."""
    pads = []
    for dim, k, s, d in zip(x.shape[2:], kernel, stride, dilation):
        out = math.ceil(dim / s)
        total = max((out - 1) * s + (k - 1) * d + 1 - dim, 0)
        pads.append((total // 2, total - total // 2))
    (t, b), (l, r) = pads
    return F.pad(x, (l, r, t, b))


class OnnxNet(torch.nn.Module):
    """The BodyPix ONNX graph as a torch module: Conv weights and biases are parameters, every
    other initializer a constant."""

    SUPPORTED = {"Conv", "Clip", "Transpose", "Shape", "Gather", "Reshape", "Min", "Max"}

    def __init__(self, model):
        super().__init__()
        self.graph = model.graph
        unsupported = {n.op_type for n in self.graph.node} - self.SUPPORTED
        if unsupported:
            raise SystemExit(f"OnnxNet: unsupported ONNX ops {sorted(unsupported)}")
        inits = {i.name: numpy_helper.to_array(i) for i in self.graph.initializer}
        conv_inputs = {name for n in self.graph.node if n.op_type == "Conv" for name in n.input[1:]}
        self.params = torch.nn.ParameterDict()
        self.key = {}
        self.consts = {}
        for name, arr in inits.items():
            if name in conv_inputs:
                k = re.sub(r"[^A-Za-z0-9_]", "_", name)
                self.key[name] = k
                self.params[k] = torch.nn.Parameter(torch.from_numpy(arr.copy()).float())
            else:
                self.consts[name] = torch.from_numpy(np.array(arr))
        self.input_name = self.graph.input[0].name
        self.output_names = [o.name for o in self.graph.output]

    def value(self, env, name):
        if name in env:
            return env[name]
        if name in self.key:
            return self.params[self.key[name]]
        return self.consts[name]

    def forward(self, x):
        env = {self.input_name: x}
        for n in self.graph.node:
            a = _attrs(n)
            ins = [self.value(env, i) for i in n.input if i]
            op = n.op_type
            if op == "Conv":
                w = ins[0 + 1]
                b = ins[2] if len(ins) > 2 else None
                stride = a.get("strides", [1, 1])
                dil = a.get("dilations", [1, 1])
                inp = ins[0]
                pad = a.get("auto_pad", b"NOTSET")
                if pad in (b"SAME_UPPER", "SAME_UPPER"):
                    inp = _same_upper_pad(inp, w.shape[2:], stride, dil)
                    padding = 0
                elif "pads" in a and any(a["pads"]):
                    p = a["pads"]
                    inp = F.pad(inp, (p[1], p[3], p[0], p[2]))
                    padding = 0
                else:
                    padding = 0
                out = F.conv2d(inp, w, b, stride=stride, padding=padding, dilation=dil, groups=a.get("group", 1))
            elif op == "Clip":
                out = torch.clamp(ins[0], a.get("min", -3.4e38), a.get("max", 3.4e38))
            elif op == "Transpose":
                out = ins[0].permute(*a["perm"])
            elif op == "Shape":
                out = torch.tensor(ins[0].shape, dtype=torch.int64)
            elif op == "Gather":
                out = ins[0][ins[1].long()]
            elif op == "Reshape":
                shape = [int(s) for s in ins[1].tolist()]
                out = ins[0].reshape(shape)
            elif op == "Min":
                out = torch.minimum(ins[0], ins[1].to(ins[0].dtype))
            elif op == "Max":
                out = torch.maximum(ins[0], ins[1].to(ins[0].dtype))
            env[n.output[0]] = out
        return {name: env[name] for name in self.output_names}

    def write_back(self, model):
        """The trained parameters written into `model`'s initializers (in place)."""
        for init in model.graph.initializer:
            if init.name in self.key:
                arr = self.params[self.key[init.name]].detach().cpu().numpy().astype(np.float32)
                init.CopyFrom(numpy_helper.from_array(arr, init.name))


# ---------------------------------------------------------------- the spec and the data
def input_size(spec, width, height):
    size = spec["input"]["size"]
    long_side, stride, offset = size["long_side"], size["stride"], size["offset"]
    s = long_side / max(width, height, 1)

    def side(n):
        k = max(round((n * s - offset) / stride), 1)
        return k * stride + offset

    return side(width), side(height)


def to_input(spec, rgb):
    """HWC uint8 RGB (already resized) -> normalised float HWC, as bodyfuse builds it."""
    norm = spec["input"]["normalise"]
    x = rgb.astype(np.float32) * norm["scale"]
    return (x - np.array(norm["mean"], np.float32)) / np.array(norm["std"], np.float32)


def part_groups(spec, classes):
    """For each canonical class index (1..), the BodyPix channels whose part it is."""
    groups = {}
    for ch, c in enumerate(spec["classes"]):
        if c["part"] not in classes:
            raise SystemExit(f"spec class {c['name']}: part {c['part']} not in the manifest's classes")
        groups.setdefault(classes.index(c["part"]), []).append(ch)
    return groups


def load_set(dirs, spec):
    items, classes = [], None
    for d in dirs:
        m = json.loads((Path(d) / "manifest.json").read_text())
        if m.get("format") != "bodyfuse-pseudolabels":
            raise SystemExit(f"{d}/manifest.json: not a bodyfuse pseudolabel manifest")
        if classes is not None and m["classes"] != classes:
            raise SystemExit(f"{d}/manifest.json: classes differ from the first set's")
        classes = m["classes"]
        for e in m["entries"]:
            img = Image.open(Path(d) / e["image"]).convert("RGB")
            lab = Image.open(Path(d) / e["category_ids"])
            w, h = input_size(spec, img.width, img.height)
            x = to_input(spec, np.asarray(img.resize((w, h), Image.BILINEAR)))
            y = np.asarray(lab.resize((w, h), Image.NEAREST)).astype(np.int64)
            items.append({"id": f"{Path(d).name}/{e['id']}", "frame": e["frame"], "x": x, "y": y})
    return items, classes


# ---------------------------------------------------------------- loss and scores
def canonical_log_probs(out, spec, groups, num_classes, size):
    """log p(canonical class) per input pixel, [1, C, H, W]."""
    heat = out[spec["output"]["logits"]].permute(0, 3, 1, 2)  # NHWC -> NCHW
    seg = out[spec["output"]["person"]["name"]].permute(0, 3, 1, 2)
    heat = F.interpolate(heat, size=size, mode="bilinear", align_corners=True)
    seg = F.interpolate(seg, size=size, mode="bilinear", align_corners=True)
    log_parts = F.log_softmax(heat, dim=1)
    log_person = F.logsigmoid(seg)
    log_bg = F.logsigmoid(-seg)
    rows = [log_bg[:, 0]]
    for c in range(1, num_classes):
        chans = groups.get(c)
        if chans is None:
            rows.append(torch.full_like(log_bg[:, 0], -30.0))
        else:
            rows.append(log_person[:, 0] + torch.logsumexp(log_parts[:, chans], dim=1))
    return torch.stack(rows, dim=1)


def run_one(net, item, spec, groups, num_classes):
    x = torch.from_numpy(item["x"])[None]
    out = net(x)
    return canonical_log_probs(out, spec, groups, num_classes, item["y"].shape)


def evaluate(net, items, spec, groups, num_classes):
    conf = np.zeros((num_classes, num_classes), np.int64)
    loss_sum, n = 0.0, 0
    with torch.no_grad():
        for it in items:
            lp = run_one(net, it, spec, groups, num_classes)
            y = torch.from_numpy(it["y"])[None]
            keep = y != 255
            if keep.sum() == 0:
                continue
            loss_sum += float(F.nll_loss(lp, torch.where(keep, y, 0), reduction="none")[keep].sum())
            n += int(keep.sum())
            pred = lp.argmax(1)[keep].numpy()
            truth = y[keep].numpy()
            np.add.at(conf, (truth, pred), 1)
    iou = []
    for c in range(num_classes):
        tp = conf[c, c]
        denom = conf[c, :].sum() + conf[:, c].sum() - tp
        if conf[c, :].sum() > 0:
            iou.append(tp / denom)
    return {"loss": loss_sum / max(n, 1), "miou": 100.0 * float(np.mean(iou)) if iou else 0.0,
            "accuracy": 100.0 * float(np.trace(conf)) / max(int(conf.sum()), 1), "pixels": n}


# ---------------------------------------------------------------- main
def check_parity(net, model_path):
    x = (np.random.RandomState(0).rand(1, 353, 481, 3).astype(np.float32) * 2 - 1)
    sess = ort.InferenceSession(str(model_path), providers=["CPUExecutionProvider"])
    ref = dict(zip([o.name for o in sess.get_outputs()], sess.run(None, {sess.get_inputs()[0].name: x})))
    with torch.no_grad():
        got = net(torch.from_numpy(x))
    return max(float(np.abs(ref[k] - got[k].numpy()).max()) for k in ref)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", action="append", required=True, help="a pseudolabel output folder (repeatable)")
    ap.add_argument("--out", required=True, help="output folder: ONNX, spec YAML, report")
    ap.add_argument("--spec", default=str(REPO / "models" / "bodypix.yaml"))
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--val-fraction", type=float, default=0.2, help="share of frames held out for the report")
    ap.add_argument("--max-images", type=int, default=0, help="use at most this many training images (0 = all)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    random.seed(a.seed)

    spec_path = Path(a.spec)
    spec = yaml.safe_load(spec_path.read_text())
    model_path = (spec_path.parent / spec["model"]).resolve()
    model = onnx.load(str(model_path))
    net = OnnxNet(model)
    parity = check_parity(net, model_path)
    print(f"torch rebuild vs ONNX Runtime: max |difference| {parity:.2e}")
    if parity > 1e-3:
        raise SystemExit("the torch rebuild of the ONNX graph does not match ONNX Runtime")

    items, classes = load_set(a.data, spec)
    groups = part_groups(spec, classes)
    frames = sorted({(it["id"].split("/")[0], it["frame"]) for it in items})
    rng = random.Random(a.seed)
    rng.shuffle(frames)
    n_val = max(1, int(round(a.val_fraction * len(frames)))) if len(frames) > 1 else 0
    val_frames = set(frames[:n_val])
    val = [it for it in items if (it["id"].split("/")[0], it["frame"]) in val_frames]
    train = [it for it in items if (it["id"].split("/")[0], it["frame"]) not in val_frames]
    if a.max_images:
        train = train[: a.max_images]
    if not train:
        raise SystemExit("no training images (more frames needed, or a smaller --val-fraction)")
    print(f"{len(train)} training and {len(val)} held-out images, {len(classes)} classes")

    before = evaluate(net, val, spec, groups, len(classes)) if val else None
    print(f"before: {before}")
    opt = torch.optim.Adam(net.parameters(), lr=a.lr)
    t0 = time.time()
    history = []
    for epoch in range(a.epochs):
        rng.shuffle(train)
        total, count = 0.0, 0
        for it in train:
            lp = run_one(net, it, spec, groups, len(classes))
            y = torch.from_numpy(it["y"])[None]
            keep = y != 255
            if keep.sum() == 0:
                continue
            loss = F.nll_loss(lp, torch.where(keep, y, 0), reduction="none")[keep].mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach())
            count += 1
        history.append(total / max(count, 1))
        print(f"epoch {epoch + 1}/{a.epochs}: training loss {history[-1]:.4f} ({time.time() - t0:.0f} s)")
    train_s = time.time() - t0
    after = evaluate(net, val, spec, groups, len(classes)) if val else None
    print(f"after: {after}")

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    net.write_back(model)
    onnx_name = "bodypix_finetuned.onnx"
    onnx.save(model, str(out / onnx_name))
    exported = check_parity(net, out / onnx_name)
    spec_text = spec_path.read_text()
    spec_text = re.sub(r"(?m)^name:.*$", f"name: {spec['name']}_finetuned", spec_text)
    spec_text = re.sub(r"(?m)^model:.*$", f"model: {onnx_name}", spec_text)
    (out / "bodypix_finetuned.yaml").write_text(spec_text)
    report = {
        "data": a.data, "spec": str(spec_path), "epochs": a.epochs, "lr": a.lr,
        "train_images": len(train), "held_out_images": len(val), "train_seconds": round(train_s, 1),
        "training_loss_per_epoch": history, "held_out_before": before, "held_out_after": after,
        "rebuild_parity_max_abs": parity, "exported_parity_max_abs": exported,
    }
    (out / "report.json").write_text(json.dumps(report, indent=2))
    lines = [
        "# BodyPix fine-tuned on pseudo labels", "",
        f"Data: {', '.join(a.data)}; {len(train)} training / {len(val)} held-out images; "
        f"{a.epochs} epochs, Adam lr {a.lr}; {train_s:.0f} s on {a.threads} CPU threads.", "",
        "| held-out pseudo labels | loss | part mIoU % | accuracy % |", "|---|---|---|---|",
    ]
    for name, m in (("before", before), ("after", after)):
        if m:
            lines.append(f"| {name} | {m['loss']:.4f} | {m['miou']:.1f} | {m['accuracy']:.1f} |")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / onnx_name}, {out / 'bodypix_finetuned.yaml'} and {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
