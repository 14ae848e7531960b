#!/usr/bin/env python3
"""Dev-only: run BodyPix (MobileNetV1 0.50, ONNX) on a simulated recording's colour images and
report part IoU against the simulator's ground-truth part images.

    python3 tools/sim_bodypix_iou.py <recording> [--model MobileNetV1-x050-stride16.onnx]

Needs `pip install onnxruntime==1.31.1 numpy pillow`. Pre/post-processing follows
models/README.md: NHWC RGB in [-1, 1] at 481 x 369 (16k + 1), logits upsampled bilinearly to
the image before the argmax; person = sigmoid(segments) > 0.5. BodyPix's 24 parts are mapped
onto the canonical 14 parts (person's own left/right) and onto the 6 Pascal-Person-Part classes.
"""
import argparse
import glob
import os

import numpy as np
import onnxruntime as ort
from PIL import Image

# BodyPix channel -> canonical Part id (src/parts.rs).
BODYPIX_TO_PART = [1, 1, 3, 3, 4, 4, 5, 5, 6, 6, 7, 8, 2, 2, 9, 9, 10, 10, 11, 11, 12, 12, 13, 14]
PART_NAMES = ["background", "head", "torso", "upper_arm_left", "upper_arm_right", "lower_arm_left", "lower_arm_right",
              "hand_left", "hand_right", "upper_leg_left", "upper_leg_right", "lower_leg_left", "lower_leg_right",
              "foot_left", "foot_right"]
# canonical -> Pascal (0 bg, 1 head, 2 torso, 3 upper arms, 4 lower arms (+hands), 5 upper legs, 6 lower legs (+feet))
TO_PASCAL = np.array([0, 1, 2, 3, 3, 4, 4, 4, 4, 5, 5, 6, 6, 6, 6], dtype=np.uint8)
PASCAL_NAMES = ["background", "head", "torso", "upper_arms", "lower_arms", "upper_legs", "lower_legs"]


def bilinear_resize(a, h, w):
    """Resize an (H, W, C) float array with align_corners=False bilinear interpolation."""
    H, W, _ = a.shape
    ys = (np.arange(h) + 0.5) * H / h - 0.5
    xs = (np.arange(w) + 0.5) * W / w - 0.5
    y0 = np.clip(np.floor(ys).astype(int), 0, H - 1)
    x0 = np.clip(np.floor(xs).astype(int), 0, W - 1)
    y1 = np.clip(y0 + 1, 0, H - 1)
    x1 = np.clip(x0 + 1, 0, W - 1)
    wy = np.clip(ys - y0, 0, 1)[:, None, None]
    wx = np.clip(xs - x0, 0, 1)[None, :, None]
    top = a[y0][:, x0] * (1 - wx) + a[y0][:, x1] * wx
    bot = a[y1][:, x0] * (1 - wx) + a[y1][:, x1] * wx
    return top * (1 - wy) + bot * wy


def parse(sess, rgb, in_w=481, in_h=369):
    h, w, _ = rgb.shape
    x = np.asarray(Image.fromarray(rgb).resize((in_w, in_h), Image.BILINEAR), dtype=np.float32) / 127.5 - 1.0
    outs = sess.run(None, {sess.get_inputs()[0].name: x[None]})
    names = [o.name for o in sess.get_outputs()]
    seg = outs[names.index("segments")][0]
    parts = outs[names.index("part_heatmaps")][0]
    seg = bilinear_resize(seg, h, w)[..., 0]
    parts = bilinear_resize(parts, h, w)
    person = seg > 0.0  # sigmoid > 0.5
    label = np.array(BODYPIX_TO_PART, dtype=np.uint8)[parts.argmax(-1)]
    label[~person] = 0
    return label


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("recording")
    ap.add_argument("--model", default="/work/shared/models/MobileNetV1-x050-stride16.onnx")
    ap.add_argument("--save", help="write predicted label PNGs under this folder")
    ap.add_argument("--pred", help="instead of running ONNX here, read <pred>/<cam>/<frame>_labels.png "
                    "(canonical part ids, e.g. from `bodyfuse parse <rec>/<cam>/color/* --out <pred>/<cam>`)")
    args = ap.parse_args()
    sess = None if args.pred else ort.InferenceSession(args.model, providers=["CPUExecutionProvider"])
    inter = np.zeros(15)
    union = np.zeros(15)
    pinter = np.zeros(7)
    punion = np.zeros(7)
    n = 0
    person_i = person_u = 0
    for cpath in sorted(glob.glob(os.path.join(args.recording, "*", "color", "*.*"))):
        cam = cpath.split(os.sep)[-3]
        frame = os.path.splitext(os.path.basename(cpath))[0]
        gpath = os.path.join(args.recording, "ground_truth", cam, "parts", frame + ".png")
        if not os.path.exists(gpath):
            continue
        rgb = np.asarray(Image.open(cpath).convert("RGB"))
        gt = np.asarray(Image.open(gpath))
        if args.pred:
            pred = np.asarray(Image.open(os.path.join(args.pred, cam, frame + "_labels.png")))
        else:
            pred = parse(sess, rgb)
        if args.save:
            os.makedirs(args.save, exist_ok=True)
            Image.fromarray(pred * 15).save(os.path.join(args.save, f"{cam}_{frame}.png"))
        for k in range(15):
            a, b = pred == k, gt == k
            inter[k] += np.logical_and(a, b).sum()
            union[k] += np.logical_or(a, b).sum()
        pp, pg = TO_PASCAL[pred], TO_PASCAL[gt]
        for k in range(7):
            a, b = pp == k, pg == k
            pinter[k] += np.logical_and(a, b).sum()
            punion[k] += np.logical_or(a, b).sum()
        person_i += np.logical_and(pred > 0, gt > 0).sum()
        person_u += np.logical_or(pred > 0, gt > 0).sum()
        n += 1
    iou = inter / np.maximum(union, 1)
    piou = pinter / np.maximum(punion, 1)
    print(f"{n} images; person (any part) IoU {100 * person_i / max(person_u, 1):.1f} %")
    print("canonical parts IoU %:")
    for k in range(15):
        print(f"  {PART_NAMES[k]:16s} {100 * iou[k]:5.1f}")
    print(f"  mean over body parts {100 * iou[1:].mean():.1f}")
    print("Pascal-Person-Part IoU %:")
    for k in range(7):
        print(f"  {PASCAL_NAMES[k]:16s} {100 * piou[k]:5.1f}")
    print(f"  mIoU (7 classes incl. background) {100 * piou.mean():.1f}")


if __name__ == "__main__":
    main()
