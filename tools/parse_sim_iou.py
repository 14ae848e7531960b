#!/usr/bin/env python3
"""Dev-only: part IoU of `bodyfuse parse` label masks against a simulated recording's ground truth.

    bodyfuse simulate --out REC --frames 2 --seed 1
    bodyfuse parse REC/cam*/color/*.png --out PARSED
    python3 tools/parse_sim_iou.py REC PARSED

Matches PARSED/*<cam>_color_<frame>_labels.png to REC/ground_truth/<cam>/parts/<frame>.png and prints
the IoU per canonical part, per Pascal-Person-Part class (left/right merged, hands into lower arms,
feet into lower legs) and for person-vs-background, accumulated over all images. Needs numpy, opencv.
"""
import glob
import os
import sys

import cv2
import numpy as np

PART_NAMES = ["background", "head", "torso", "upper_arm_left", "upper_arm_right", "lower_arm_left", "lower_arm_right",
              "hand_left", "hand_right", "upper_leg_left", "upper_leg_right", "lower_leg_left", "lower_leg_right",
              "foot_left", "foot_right"]
TO_PASCAL = np.array([0, 1, 2, 3, 3, 4, 4, 4, 4, 5, 5, 6, 6, 6, 6], dtype=np.uint8)
PASCAL_NAMES = ["background", "head", "torso", "upper_arms", "lower_arms", "upper_legs", "lower_legs"]


def iou_table(conf, names):
    rows = []
    for k, n in enumerate(names):
        inter = conf[k, k]
        union = conf[k, :].sum() + conf[:, k].sum() - inter
        rows.append((n, inter / union if union else float("nan"), int(conf[k, :].sum())))
    return rows


def main():
    rec, parsed = sys.argv[1], sys.argv[2]
    conf = np.zeros((15, 15), np.int64)  # [gt, pred]
    n = 0
    for gt_path in sorted(glob.glob(os.path.join(rec, "ground_truth", "*", "parts", "*.png"))):
        cam = gt_path.split(os.sep)[-3]
        frame = os.path.splitext(os.path.basename(gt_path))[0]
        cands = glob.glob(os.path.join(parsed, f"*{cam}_color_{frame}_labels.png"))
        cands = [c for c in cands if os.path.basename(os.path.normpath(rec)) in os.path.basename(c)] or cands
        if len(cands) != 1:
            continue
        gt = cv2.imread(gt_path, cv2.IMREAD_UNCHANGED)
        pred = cv2.imread(cands[0], cv2.IMREAD_UNCHANGED)
        conf += np.bincount(gt.astype(np.int64).ravel() * 15 + pred.ravel(), minlength=225).reshape(15, 15)
        n += 1
    print(f"{n} image(s) of {rec}")
    if n == 0:
        return
    pconf = np.zeros((7, 7), np.int64)
    for g in range(15):
        for p in range(15):
            pconf[TO_PASCAL[g], TO_PASCAL[p]] += conf[g, p]
    person = np.array([[conf[0, 0], conf[0, 1:].sum()], [conf[1:, 0].sum(), conf[1:, 1:].sum()]])
    print("person IoU %.3f" % (person[1, 1] / (person[1, :].sum() + person[:, 1].sum() - person[1, 1])))
    pas = iou_table(pconf, PASCAL_NAMES)
    print("Pascal classes: " + ", ".join(f"{n} {v:.3f}" for n, v, _ in pas[1:]) + "  mean %.3f" % np.nanmean([v for _, v, _ in pas[1:]]))
    can = iou_table(conf, PART_NAMES)
    print("canonical parts: " + ", ".join(f"{n} {v:.3f}" for n, v, _ in can[1:]) + "  mean %.3f" % np.nanmean([v for _, v, _ in can[1:]]))
    swapped = sum(conf[k, Part] for k, Part in [(3, 4), (4, 3), (5, 6), (6, 5), (9, 10), (10, 9), (11, 12), (12, 11)])
    same = sum(conf[k, k] for k in [3, 4, 5, 6, 9, 10, 11, 12])
    print(f"limb pixels with the right part but the wrong side: {swapped} vs right side: {same}")


if __name__ == "__main__":
    main()
