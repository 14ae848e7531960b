#!/usr/bin/env python3
"""Makes the body-model golden fixtures in tests/data/body/ (dev-only; needs numpy, torch, smplx).

1. A random SMPL-X-layout model `random_smplx.npz` (no licensed data): 300 vertices, 55 joints,
   a random kinematic tree (every parent before its child, as smplx requires), 10 shape + 10
   expression directions, 486 pose-corrective features, a dense J_regressor, dense skinning
   weights on 1-4 nearby joints, random hand PCA and landmarks (smplx's SMPLX class needs them).
   Big arrays hold float16-representable values stored as float32, so the file compresses; every
   other float array holds float32-representable values (smplx casts model arrays to float32 when
   it loads them, so this keeps that cast lossless and the parity about the arithmetic).
2. `with_pickled_keys.npz`: the same model (zero pose correctives, to stay small) plus pickled
   `joint2num`/`part2num` object arrays, as real SMPL-X files carry.
3. Random parameter sets in SMPL-X naming (`golden_params.json`), including rotations close to pi,
   tiny rotations and zero, evaluated by the `smplx` package's own SMPLX class in float64
   (`use_pca=False, flat_hand_mean=True`) -> `golden_outputs.npz` (`vertices_<k>`, `joints_<k>`;
   the 55 kinematic joints). smplx's extra vertex-picked joints index SMPL-X's real vertex ids,
   which a 300-vertex model does not have, so that selector is replaced by the identity; it does
   not take part in LBS.

Usage: python3 tools/body_make_golden.py [OUT_DIR]   (default tests/data/body)
"""
import json
import os
import sys
import tempfile

import numpy as np
import torch
import smplx

NV, NJ, NB, NE = 300, 55, 10, 10
SEED = 20261213


def f16(a):
    return a.astype(np.float16).astype(np.float32)


def f32(a):
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def random_model(rng):
    parents = np.full(NJ, -1, dtype=np.int64)
    joints = np.zeros((NJ, 3))
    for j in range(1, NJ):
        parents[j] = rng.integers(max(0, j - 5), j)
        joints[j] = joints[parents[j]] + rng.normal(0, 0.12, 3)
    home = rng.integers(0, NJ, NV)
    v_template = joints[home] + rng.normal(0, 0.05, (NV, 3))
    weights = np.zeros((NV, NJ))
    for i in range(NV):
        d = np.linalg.norm(joints - v_template[i], axis=1)
        k = rng.integers(1, 5)
        near = np.argsort(d)[:k]
        w = rng.uniform(0.05, 1.0, k)
        weights[i, near] = f32(w / w.sum())
    j_regressor = np.zeros((NJ, NV))
    for j in range(NJ):
        k = rng.integers(2, 9)
        idx = rng.choice(NV, k, replace=False)
        w = rng.uniform(0.1, 1.0, k)
        j_regressor[j, idx] = f32(w / w.sum())
    faces = np.stack([rng.choice(NV, 3, replace=False) for _ in range(2 * NV)]).astype(np.int64)
    return {
        "v_template": f32(v_template),
        "f": faces,
        "shapedirs": f16(rng.normal(0, 0.02, (NV, 3, NB + NE))),
        "posedirs": f16(rng.normal(0, 0.01, (NV, 3, 9 * (NJ - 1)))),
        "J_regressor": j_regressor,
        "weights": weights,
        "kintree_table": np.stack([parents, np.arange(NJ)]),
        "hands_componentsl": f32(rng.normal(0, 0.3, (12, 45))),
        "hands_componentsr": f32(rng.normal(0, 0.3, (12, 45))),
        "hands_meanl": f32(rng.normal(0, 0.1, 45)),
        "hands_meanr": f32(rng.normal(0, 0.1, 45)),
        "lmk_faces_idx": rng.integers(0, len(faces), 8).astype(np.int64),
        "lmk_bary_coords": f32(rng.dirichlet(np.ones(3), 8)),
    }


class KinematicJointsOnly(torch.nn.Module):
    """Stands in for smplx's VertexJointSelector (which picks SMPL-X's real vertex ids)."""

    def forward(self, vertices, joints):
        return joints


def random_axis_angles(rng, n, angle_range):
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(*angle_range, size=(n, 1))
    return axis * angle


def param_sets(rng):
    cases = []

    def case(name, betas=0.0, expr=0.0, angle=None, transl=0.0):
        pose = random_axis_angles(rng, NJ, angle) if angle else np.zeros((NJ, 3))
        p = {
            "betas": (rng.normal(0, 1, NB) * betas).tolist(),
            "expression": (rng.normal(0, 1, NE) * expr).tolist(),
            "global_orient": pose[0].tolist(),
            "body_pose": pose[1:22].ravel().tolist(),
            "jaw_pose": pose[22].tolist(),
            "leye_pose": pose[23].tolist(),
            "reye_pose": pose[24].tolist(),
            "left_hand_pose": pose[25:40].ravel().tolist(),
            "right_hand_pose": pose[40:55].ravel().tolist(),
            "transl": (rng.normal(0, 1, 3) * transl).tolist(),
        }
        cases.append((name, p))

    case("zero")
    case("shape_expression", betas=2.0, expr=2.0)
    case("moderate_pose", angle=(0.0, 1.0))
    case("large_rotations", betas=1.0, angle=(2.5, np.pi - 1e-3))
    case("tiny_rotations", angle=(0.0, 1e-6))
    case("everything", betas=1.5, expr=1.0, angle=(0.0, np.pi), transl=1.0)
    case("everything_2", betas=3.0, expr=3.0, angle=(1.0, 3.1), transl=2.0)
    return cases


def main():
    out_dir = sys.argv[1] if len(sys.argv) > 1 else os.path.join("tests", "data", "body")
    os.makedirs(out_dir, exist_ok=True)
    rng = np.random.default_rng(SEED)
    model = random_model(rng)
    model_path = os.path.join(out_dir, "random_smplx.npz")
    np.savez_compressed(model_path, **model)

    with tempfile.TemporaryDirectory() as tmp:
        np.savez(os.path.join(tmp, "SMPLX_NEUTRAL.npz"), **model)
        body = smplx.SMPLX(
            tmp, gender="neutral", num_betas=NB, num_expression_coeffs=NE, use_pca=False,
            flat_hand_mean=True, dtype=torch.float64,
        )
    body.vertex_joint_selector = KinematicJointsOnly()

    cases = param_sets(rng)
    outputs = {}
    for k, (name, p) in enumerate(cases):
        t = {key: torch.tensor(np.asarray(v, dtype=np.float64)).reshape(1, -1) for key, v in p.items()}
        with torch.no_grad():
            out = body(**t)
        outputs[f"vertices_{k}"] = out.vertices[0].numpy().astype(np.float64)
        outputs[f"joints_{k}"] = out.joints[0, :NJ].numpy().astype(np.float64)
    np.savez_compressed(os.path.join(out_dir, "golden_outputs.npz"), **outputs)
    with open(os.path.join(out_dir, "golden_params.json"), "w") as fh:
        json.dump([{"name": name, "params": p} for name, p in cases], fh, indent=1)
    # The same model with the pickled object arrays real SMPL-X files carry (the loader skips them).
    pickled = dict(model)
    pickled["joint2num"] = np.array({"pelvis": 0, "left_hip": 1}, dtype=object)
    pickled["part2num"] = np.array([{"global": 0}], dtype=object)
    # Keep this fixture small: drop the pose correctives' bulk by storing them as float16-valued zeros.
    pickled["posedirs"] = np.zeros_like(model["posedirs"])
    np.savez_compressed(os.path.join(out_dir, "with_pickled_keys.npz"), **pickled)
    print(f"wrote {model_path}, golden_outputs.npz, golden_params.json ({len(cases)} cases), with_pickled_keys.npz")


if __name__ == "__main__":
    main()
