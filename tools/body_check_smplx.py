#!/usr/bin/env python3
"""Checks bodyfuse's forward pass against the `smplx` package on a full-size SMPL-X file (dev-only).

With `--model SMPLX_NEUTRAL.npz` it uses your own (licensed) SMPL-X file; without it, it writes a
random SMPL-X-size file (10475 vertices, 55 joints, 300 + 100 shape/expression directions, 486
pose features, float64 arrays, uint32 faces, a kintree root marked 2^32 - 1, pickled
`joint2num`/`part2num` keys, like the real files) to the work directory. It then poses the model
with random parameters (rotations up to 3 rad) in smplx (float64, use_pca=False,
flat_hand_mean=True), runs `bodyfuse model forward` on the same parameters and prints the largest
vertex and joint distances.

Usage: python3 tools/body_check_smplx.py [--model FILE] [--bodyfuse PATH] [--workdir DIR]
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import torch
import smplx

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from body_make_golden import KinematicJointsOnly, random_axis_angles  # noqa: E402

NV, NJ = 10475, 55


def random_full_size_model(rng):
    parents = np.full(NJ, -1, dtype=np.int64)
    joints = np.zeros((NJ, 3))
    for j in range(1, NJ):
        parents[j] = rng.integers(max(0, j - 5), j)
        joints[j] = joints[parents[j]] + rng.normal(0, 0.12, 3)
    v = joints[rng.integers(0, NJ, NV)] + rng.normal(0, 0.05, (NV, 3))
    d = np.linalg.norm(v[:, None] - joints[None], axis=2)
    weights = np.zeros((NV, NJ))
    w = rng.uniform(0.05, 1, (NV, 4))
    np.put_along_axis(weights, np.argsort(d, axis=1)[:, :4], w / w.sum(1, keepdims=True), axis=1)
    jr = np.zeros((NJ, NV))
    for j in range(NJ):
        jr[j, rng.choice(NV, 6, replace=False)] = 1 / 6
    kt = np.stack([parents, np.arange(NJ)]).astype(np.int64)
    kt[0, 0] = 4294967295
    nf = 20908
    return {
        "v_template": v, "f": rng.integers(0, NV, (nf, 3)).astype(np.uint32),
        "shapedirs": rng.normal(0, 0.01, (NV, 3, 400)), "posedirs": rng.normal(0, 0.003, (NV, 3, 486)),
        "J_regressor": jr, "weights": weights, "kintree_table": kt,
        "hands_componentsl": rng.normal(0, .3, (45, 45)), "hands_componentsr": rng.normal(0, .3, (45, 45)),
        "hands_meanl": rng.normal(0, .1, 45), "hands_meanr": rng.normal(0, .1, 45),
        "lmk_faces_idx": rng.integers(0, nf, 51), "lmk_bary_coords": rng.dirichlet(np.ones(3), 51),
        "joint2num": np.array({"pelvis": 0}, dtype=object), "part2num": np.array({"global": 0}, dtype=object),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model")
    ap.add_argument("--bodyfuse", default=shutil.which("bodyfuse") or "target/release/bodyfuse")
    ap.add_argument("--workdir")
    args = ap.parse_args()
    work = args.workdir or tempfile.mkdtemp(prefix="bodyfuse_smplx_check_")
    os.makedirs(work, exist_ok=True)
    rng = np.random.default_rng(5)
    model_path = os.path.join(work, "SMPLX_NEUTRAL.npz")
    if args.model:
        shutil.copy(args.model, model_path)
    else:
        np.savez(model_path, **random_full_size_model(rng))
    with np.load(model_path, allow_pickle=True) as z:
        n_dirs = z["shapedirs"].shape[-1]
    nb, ne = (300, n_dirs - 300) if n_dirs >= 400 else (10, 10)
    body = smplx.SMPLX(work, gender="neutral", num_betas=nb, num_expression_coeffs=ne, use_pca=False,
                       flat_hand_mean=True, dtype=torch.float64)
    body.vertex_joint_selector = KinematicJointsOnly()
    pose = random_axis_angles(rng, NJ, (0.0, 3.0))
    p = {"betas": rng.normal(0, 1, nb).tolist(), "expression": rng.normal(0, 1, ne).tolist(),
         "global_orient": pose[0].tolist(), "body_pose": pose[1:22].ravel().tolist(), "jaw_pose": pose[22].tolist(),
         "leye_pose": pose[23].tolist(), "reye_pose": pose[24].tolist(),
         "left_hand_pose": pose[25:40].ravel().tolist(), "right_hand_pose": pose[40:55].ravel().tolist(),
         "transl": rng.normal(0, 1, 3).tolist()}
    t = {k: torch.tensor(np.asarray(x)).reshape(1, -1) for k, x in p.items()}
    with torch.no_grad():
        out = body(**t)
    params_path, out_path = os.path.join(work, "params.json"), os.path.join(work, "bodyfuse.npz")
    with open(params_path, "w") as fh:
        json.dump(p, fh)
    subprocess.run([args.bodyfuse, "model", "forward", "--model", model_path, "--params", params_path, "--out", out_path], check=True)
    got = np.load(out_path)
    ev = np.linalg.norm(got["vertices"] - out.vertices[0].numpy(), axis=1).max()
    ej = np.linalg.norm(got["joints"] - out.joints[0, :NJ].numpy(), axis=1).max()
    print(f"bodyfuse vs smplx ({'your file' if args.model else 'random SMPL-X-size file'}, {nb} betas + {ne} expression): "
          f"max vertex error {ev:.3e} m, max joint error {ej:.3e} m")


if __name__ == "__main__":
    main()
