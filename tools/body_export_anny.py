#!/usr/bin/env python3
"""Regenerates models/anny/anny.npz from the PyPI `anny` package (dev-only; needs torch, anny==0.6.2).

Anny (MakeHuman data CC0-1.0, Anny code Apache-2.0, (C) 2025 NAVER Corp.) is exported into the
SMPL-X npz key layout that bodyfuse's loader reads:

1. Sample N phenotypes (gender, age, muscle, weight, height, proportions ~ U[0, 1]) and take
   Anny's rest mesh and rest bone heads for each.
2. PCA over the stacked [vertices, joints] (joints weighted so they shape the basis too): the mean is
   `v_template`/`J_template`, the first K components scaled by their standard deviation are
   `shapedirs`/`J_shapedirs` (so beta ~ N(0, 1) spans the sampled phenotypes, and joints are
   exactly linear in beta). Reports the reconstruction error on held-out phenotypes.
3. Skinning weights and the bone tree from Anny's rig; `J_regressor` fitted as an affine
   least-squares map from vertices (a fallback for tools that regress joints; the loader uses
   J_template/J_shapedirs); no pose correctives (Anny has none).
4. Vertex part labels from Anny's bone names and skinning weights (same rule as the Rust
   `body::labels`), `neck` bones counted as head.
5. Checks the layout's LBS semantics against Anny's own forward pass: random local rotations in
   Anny -> world rotations per joint -> SMPL-style axis-angle per joint -> plain LBS on the exact
   rest mesh of that phenotype, compared with Anny's posed vertices.
6. Packs (tools/body_pack_npz.py: CSR weights, canonical part ids) and writes OUT.

Usage: python3 tools/body_export_anny.py [OUT] [--samples N] [--components K] [--compare REF.npz]
First use builds Anny's caches (several minutes on 2 cores).
"""
import argparse
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import body_pack_npz  # noqa: E402

CANONICAL = body_pack_npz.CANONICAL_PARTS


def part_from_bone_name(name: str):
    """Mirror of src/body/labels.rs part_from_joint_name."""
    n = name.lower()
    has = lambda keys: any(k in n for k in keys)  # noqa: E731
    if has(["head", "neck", "jaw", "eye", "skull", "tongue", "teeth"]):
        return "head"
    if has(["collar", "clavicle", "spine", "pelvis", "root", "chest", "torso", "belly", "abdomen", "breast"]):
        return "torso"
    if has(["toe", "foot", "ankle", "heel"]):
        limb = "foot"
    elif has(["knee", "lowerleg", "calf", "shin"]):
        limb = "lower_leg"
    elif has(["hip", "upperleg", "thigh"]):
        limb = "upper_leg"
    elif has(["wrist", "hand", "finger", "thumb", "index", "middle", "ring", "pinky", "metacarpal", "palm"]):
        limb = "hand"
    elif has(["elbow", "lowerarm", "forearm"]):
        limb = "lower_arm"
    elif has(["shoulder", "upperarm"]):
        limb = "upper_arm"
    else:
        return None
    left = n.startswith("left") or n.startswith("l_") or n.endswith(".l") or n.endswith("_l") or "left" in n
    right = n.startswith("right") or n.startswith("r_") or n.endswith(".r") or n.endswith("_r") or "right" in n
    if left == right:
        return None
    return f"{limb}_{'left' if left else 'right'}"


def rotation_to_axis_angle(r):
    """Batched 3x3 rotation -> axis-angle (robust near pi)."""
    import roma

    return roma.rotmat_to_rotvec(torch.as_tensor(r)).numpy()


def axis_angle_to_rotation(v):
    import roma

    return roma.rotvec_to_rotmat(torch.as_tensor(v)).numpy()


def lbs_numpy(v_rest, j_rest, parents, weights, pose, transl):
    """Plain SMPL-style LBS (no correctives) in float64."""
    nj = len(parents)
    rots = axis_angle_to_rotation(pose)
    q = np.zeros((nj, 3, 3))
    t = np.zeros((nj, 3))
    for j in range(nj):
        p = parents[j]
        if p < 0:
            q[j], t[j] = rots[j], j_rest[j]
        else:
            q[j] = q[p] @ rots[j]
            t[j] = q[p] @ (j_rest[j] - j_rest[p]) + t[p]
    a = np.zeros((nj, 3, 4))
    a[:, :, :3] = q
    a[:, :, 3] = t - np.einsum("jab,jb->ja", q, j_rest)
    blended = np.einsum("vj,jab->vab", weights, a)
    v = np.einsum("vab,vb->va", blended[:, :, :3], v_rest) + blended[:, :, 3]
    return v + transl, t + transl


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out", nargs="?", default=os.path.join("models", "anny", "anny.npz"))
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--components", type=int, default=16)
    ap.add_argument("--joint-weight", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--compare", help="a reference export to compare part labels / template with")
    args = ap.parse_args()

    import anny

    torch.set_grad_enabled(False)
    t0 = time.time()
    model = anny.Anny().to(dtype=torch.float64)
    print(f"anny {anny.__version__}: built in {time.time() - t0:.0f} s, {model.bone_count} bones")
    labels = list(model.phenotype_labels)
    bone_names = list(model.bone_labels)
    parents = np.asarray(model.bone_parents, dtype=np.int64)
    parents[0] = -1
    faces = model.get_triangular_faces().cpu().numpy().astype(np.int64)

    # 1. Sample phenotypes -> rest meshes and joints.
    rng = np.random.default_rng(args.seed)
    n_total = args.samples + 200
    phen = rng.uniform(0.0, 1.0, (n_total, len(labels)))
    verts, joints = [], []
    for s in range(0, n_total, 100):
        out = model(phenotype_kwargs=torch.as_tensor(phen[s:s + 100]))
        verts.append(out["rest_vertices"].cpu().numpy())
        joints.append(out["rest_bone_heads"].cpu().numpy())
    verts = np.concatenate(verts)
    joints = np.concatenate(joints)
    nv, nj = verts.shape[1], joints.shape[1]
    print(f"sampled {n_total} phenotypes: {nv} vertices, {nj} joints ({time.time() - t0:.0f} s)")

    # 2. PCA on [vertices, w * joints] over the training samples.
    train, test = slice(0, args.samples), slice(args.samples, n_total)
    x = np.concatenate([verts.reshape(n_total, -1), args.joint_weight * joints.reshape(n_total, -1)], axis=1)
    mean = x[train].mean(0)
    xc = x[train] - mean
    gram = xc @ xc.T
    evals, evecs = np.linalg.eigh(gram)
    order = np.argsort(evals)[::-1][: args.components]
    sv = np.sqrt(np.maximum(evals[order], 0))
    comps = (evecs[:, order].T @ xc) / sv[:, None]  # K x D, orthonormal rows
    # Deterministic signs: component 0 makes the body taller (Z up), the others have their largest
    # entry positive.
    nvx_ = 3 * verts.shape[1]
    for k in range(len(comps)):
        if k == 0:
            z = comps[k, :nvx_].reshape(-1, 3)[:, 2]
            zt = mean[:nvx_].reshape(-1, 3)[:, 2]
            flip = z[zt.argmax()] - z[zt.argmin()] < 0
        else:
            flip = comps[k, np.abs(comps[k]).argmax()] < 0
        if flip:
            comps[k] *= -1
    std = sv / np.sqrt(args.samples)
    dirs = comps * std[:, None]  # beta ~ N(0, 1)
    explained = np.cumsum(evals[np.argsort(evals)[::-1]]) / evals.sum()
    nvx = 3 * nv
    v_template = mean[:nvx].reshape(nv, 3)
    j_template = (mean[nvx:] / args.joint_weight).reshape(nj, 3)
    shapedirs = dirs[:, :nvx].T.reshape(nv, 3, args.components)
    j_shapedirs = (dirs[:, nvx:] / args.joint_weight).T.reshape(nj, 3, args.components)
    beta = (x[test] - mean) @ comps.T / std
    rec = mean + beta @ dirs
    v_err = np.linalg.norm((rec[:, :nvx] - x[test][:, :nvx]).reshape(-1, nv, 3), axis=2)
    j_err = np.linalg.norm(((rec[:, nvx:] - x[test][:, nvx:]) / args.joint_weight).reshape(-1, nj, 3), axis=2)
    print(f"PCA K={args.components}: explained {explained[args.components - 1]:.6f}; held-out vertex error "
          f"max {v_err.max() * 1e3:.1f} mm mean {v_err.mean() * 1e3:.2f} mm; joint error max {j_err.max() * 1e3:.1f} mm")

    # 3. Skinning weights, affine joint regressor.
    bw = model.vertex_bone_weights.cpu().numpy()
    bi = model.vertex_bone_indices.cpu().numpy()
    weights = np.zeros((nv, nj))
    for k in range(bw.shape[1]):
        np.add.at(weights, (np.arange(nv), bi[:, k]), bw[:, k])
    weights[np.abs(weights) < 1e-12] = 0.0
    # Affine regressor per joint from its 128 nearest template vertices: ridge least squares over the
    # samples with the weights summing to one (substitution w_0 = 1 - sum(rest)).
    j_regressor = np.zeros((nj, nv))
    for j in range(nj):
        cand = np.argsort(np.linalg.norm(v_template - j_template[j], axis=1))[:128]
        a_mat = verts[train][:, cand, :].transpose(0, 2, 1).reshape(-1, len(cand))
        b_vec = joints[train][:, j, :].reshape(-1)
        a0 = a_mat[:, :1]
        m = a_mat[:, 1:] - a0
        lam = 1e-6 * np.trace(m.T @ m) / m.shape[1]
        sol = np.linalg.solve(m.T @ m + lam * np.eye(m.shape[1]), m.T @ (b_vec - a0[:, 0]))
        j_regressor[j, cand] = np.concatenate([[1.0 - sol.sum()], sol])
    jr_err = np.linalg.norm(np.einsum("jv,nvc->njc", j_regressor, verts[test]) - joints[test], axis=2)
    worst = int(jr_err.max(0).argmax())
    print(f"affine J_regressor: held-out joint error max {jr_err.max() * 1e3:.1f} mm ({bone_names[worst]}), "
          f"median joint's max {np.median(jr_err.max(0)) * 1e3:.1f} mm")

    # Keypoints: Anny's own COCO-WholeBody-style regressor.
    kp = anny.KeypointsRegressor.coco(model)
    coco_regressor = kp.regression_weights.cpu().numpy().astype(np.float64)
    coco_names = list(kp.labels) if hasattr(kp, "labels") else [f"keypoint_{i}" for i in range(len(coco_regressor))]

    # 4. Part labels from bones.
    bone_part = [part_from_bone_name(n) or "torso" for n in bone_names]
    mass = np.zeros((nv, len(CANONICAL)))
    for j, p in enumerate(bone_part):
        mass[:, CANONICAL.index(p)] += weights[:, j]
    vertex_part = mass[:, 1:].argmax(1) + 1

    # 5. LBS semantics check against Anny's forward pass.
    p0 = torch.as_tensor(rng.uniform(0.2, 0.8, (1, len(labels))))
    deltas = torch.eye(4, dtype=torch.float64).repeat(1, nj, 1, 1)
    deltas[0, :, :3, :3] = torch.as_tensor(axis_angle_to_rotation(rng.normal(0, 0.4, (nj, 3))))
    out = model(pose_parameters=deltas, phenotype_kwargs=p0)
    rest_v = out["rest_vertices"][0].numpy()
    rest_j = out["rest_bone_heads"][0].numpy()
    world = out["bone_poses"][0].numpy()
    rest_pose = out["rest_bone_poses"][0].numpy()
    transforms = world @ np.linalg.inv(rest_pose)
    q = transforms[:, :3, :3]
    local = np.stack([q[j] if parents[j] < 0 else q[parents[j]].T @ q[j] for j in range(nj)])
    pose = rotation_to_axis_angle(local)
    transl = transforms[0, :3, 3] - (rest_j[0] - q[0] @ rest_j[0])
    v_lbs, _ = lbs_numpy(rest_v, rest_j, parents, weights, pose, transl)
    lbs_err = np.abs(v_lbs - out["vertices"][0].numpy()).max()
    print(f"SMPL-X-layout LBS vs Anny forward (random pose, exact rest mesh): max error {lbs_err:.2e} m")

    dense = {
        "v_template": v_template,
        "f": faces,
        "shapedirs": shapedirs,
        "posedirs": np.zeros((nv, 3, 0)),
        "J_template": j_template,
        "J_shapedirs": j_shapedirs,
        "J_regressor": j_regressor,
        "weights": weights,
        "kintree_table": np.stack([parents, np.arange(nj)]),
        "joint_names": np.asarray(bone_names),
        "vertex_part_fine": vertex_part.astype(np.uint8),
        "part_names_fine": np.asarray(CANONICAL),
        "coco_regressor": coco_regressor,
        "coco_names": np.asarray(coco_names),
        "pca_std": std,
        "phenotype_labels": np.asarray(labels),
    }
    if args.compare:
        with np.load(args.compare) as ref:
            names = [str(s) for s in ref["part_names_fine"]]
            ref_parts = np.array([CANONICAL.index(body_pack_npz.canonical_part_name(names[i])) for i in ref["vertex_part_fine"]])
            print(f"part labels agree with {args.compare} on {np.mean(ref_parts == vertex_part) * 100:.1f}% of vertices")
            print(f"template differs from the reference by max {np.abs(ref['v_template'] - v_template).max() * 1e3:.1f} mm")
            if "coco_regressor" in ref.files and ref["coco_regressor"].shape == coco_regressor.shape:
                print(f"coco regressor differs from the reference by max {np.abs(ref['coco_regressor'] - coco_regressor).max():.2e}")
    packed = body_pack_npz.pack(dense)
    body_pack_npz.check_roundtrip(dense, packed)
    np.savez_compressed(args.out, **packed)
    print(f"wrote {args.out} ({os.path.getsize(args.out) / 1e6:.2f} MB) in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
