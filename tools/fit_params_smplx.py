#!/usr/bin/env python3
"""Checks that a SMPL-X fit's params.npz / params.json load in the `smplx` package (dev-only).

Writes a random SMPL-X-size model file (or takes yours with --model), runs `bodyfuse run` on the
shipped sample with it (one frame), then loads every person_<track>.params.npz and .params.json
into smplx.SMPLX (use_pca=False, flat_hand_mean=True, float64; the arrays as written, by name)
and compares the posed vertices with the written person_<track>.mesh.ply (float32). Prints the
largest vertex distance per file; exits 1 when one is above 1e-5 m.

Needs numpy, torch and smplx (PyPI). Usage:
  python3 tools/fit_params_smplx.py [--model SMPLX_NEUTRAL.npz] [--bodyfuse PATH] [--workdir DIR]
"""
import argparse
import glob
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import smplx
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from body_check_smplx import random_full_size_model  # noqa: E402

BLOCKS = ["global_orient", "body_pose", "jaw_pose", "leye_pose", "reye_pose", "left_hand_pose",
          "right_hand_pose", "betas", "expression", "transl"]


def read_mesh_ply(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode()
    n = int(next(l.split()[2] for l in header.splitlines() if l.startswith("element vertex")))
    return np.frombuffer(data[end:end + 12 * n], dtype="<f4").reshape(n, 3).astype(np.float64)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model")
    ap.add_argument("--bodyfuse", default=shutil.which("bodyfuse") or "target/release/bodyfuse")
    ap.add_argument("--workdir")
    args = ap.parse_args()
    work = args.workdir or tempfile.mkdtemp(prefix="bodyfuse_fit_smplx_")
    os.makedirs(work, exist_ok=True)
    model_path = os.path.join(work, "SMPLX_NEUTRAL.npz")
    if args.model:
        shutil.copy(args.model, model_path)
    else:
        np.savez(model_path, **random_full_size_model(np.random.default_rng(5)))
    out = os.path.join(work, "run")
    subprocess.run([args.bodyfuse, "run", "examples/sample", "--model", model_path, "--frames", "0",
                    "--no-rrd", "--out", out], check=True, stdout=subprocess.DEVNULL)
    worst = 0.0
    for npz_path in sorted(glob.glob(os.path.join(out, "frames", "*_fits", "person_*.params.npz"))):
        mesh = read_mesh_ply(npz_path.replace(".params.npz", ".mesh.ply"))
        with np.load(npz_path) as z:
            from_npz = {k: z[k] for k in z.files}
        from_json = json.load(open(npz_path.replace(".npz", ".json")))
        for name, arrays in [("npz", from_npz), ("json", from_json)]:
            missing = [k for k in BLOCKS if k not in arrays]
            if missing:
                print(f"{npz_path} ({name}): missing {missing}")
                sys.exit(1)
            nb, ne = np.size(arrays["betas"]), np.size(arrays["expression"])
            body = smplx.SMPLX(work, gender="neutral", num_betas=nb, num_expression_coeffs=ne, use_pca=False,
                               flat_hand_mean=True, dtype=torch.float64)
            t = {k: torch.tensor(np.asarray(arrays[k], dtype=np.float64)).reshape(1, -1) for k in BLOCKS}
            with torch.no_grad():
                v = body(**t).vertices[0].numpy()
            err = np.linalg.norm(v - mesh, axis=1).max()
            worst = max(worst, err)
            shapes = {k: list(np.shape(arrays[k])) for k in BLOCKS}
            print(f"{os.path.relpath(npz_path, out)} ({name}): max vertex distance to the mesh {err:.2e} m; shapes {shapes}")
    print(f"worst {worst:.2e} m ({'ok' if worst < 1e-5 else 'FAILED'}: threshold 1e-5 m)")
    sys.exit(0 if worst < 1e-5 else 1)


if __name__ == "__main__":
    main()
