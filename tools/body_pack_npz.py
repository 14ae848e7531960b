#!/usr/bin/env python3
"""Packs a dense SMPL-X-layout body-model npz into bodyfuse's shipped layout (dev-only tool).

What it does (all lossless except the float64 -> float32 cast of the big arrays):
- `weights`, `J_regressor`, `coco_regressor` (dense, mostly zeros) are stored as CSR triples
  `<key>_csr_indptr` (int64, rows+1), `<key>_csr_indices` (int32), `<key>_csr_data` (float32)
  plus `<key>_csr_shape` (int64 [rows, cols]); only exact non-zeros are kept.
- `vertex_part_fine` is relabelled to bodyfuse's canonical `parts::Part` ids (0 = background,
  see src/parts.rs) and `part_names_fine` is rewritten to the canonical names, so that the
  Rust loader's name mapping is the identity. A `neck` label folds into `head` (as the
  Pascal-Person-Part grouping of the reference export does).
- Everything else numeric that bodyfuse reads is copied; unused extras are dropped.

Usage: python3 tools/body_pack_npz.py IN.npz OUT.npz
"""
import sys

import numpy as np

# Mirrors src/parts.rs (Part ids are the list indices).
CANONICAL_PARTS = [
    "background", "head", "torso", "upper_arm_left", "upper_arm_right", "lower_arm_left",
    "lower_arm_right", "hand_left", "hand_right", "upper_leg_left", "upper_leg_right",
    "lower_leg_left", "lower_leg_right", "foot_left", "foot_right",
]


def canonical_part_name(name: str) -> str:
    n = name.strip().lower()
    if n == "neck":
        return "head"
    for suffix, side in (("_l", "_left"), ("_r", "_right"), (".l", "_left"), (".r", "_right")):
        if n.endswith(suffix):
            n = n[: -len(suffix)] + side
            break
    if n not in CANONICAL_PARTS:
        raise ValueError(f"part name {name!r} has no canonical bodyfuse part")
    return n


def to_csr(dense):
    dense = np.asarray(dense)
    rows, cols = dense.shape
    indptr = np.zeros(rows + 1, dtype=np.int64)
    indices, data = [], []
    for r in range(rows):
        nz = np.flatnonzero(dense[r])
        indices.append(nz.astype(np.int32))
        data.append(dense[r, nz].astype(np.float32))
        indptr[r + 1] = indptr[r] + len(nz)
    return {
        "indptr": indptr,
        "indices": np.concatenate(indices) if indices else np.zeros(0, np.int32),
        "data": np.concatenate(data) if data else np.zeros(0, np.float32),
        "shape": np.array([rows, cols], dtype=np.int64),
    }


def pack(src: dict) -> dict:
    out = {}
    out["v_template"] = np.asarray(src["v_template"], dtype=np.float32)
    out["f"] = np.asarray(src["f"], dtype=np.int32)
    out["shapedirs"] = np.asarray(src["shapedirs"], dtype=np.float32)
    out["posedirs"] = np.asarray(src["posedirs"], dtype=np.float32)
    out["kintree_table"] = np.asarray(src["kintree_table"], dtype=np.int64)
    for key in ("J_template", "J_shapedirs"):
        if key in src:
            out[key] = np.asarray(src[key], dtype=np.float32)
    for key in ("weights", "J_regressor", "coco_regressor"):
        if key in src:
            for part, arr in to_csr(src[key]).items():
                out[f"{key}_csr_{part}"] = arr
    for key in ("joint_names", "coco_names", "phenotype_labels"):
        if key in src:
            out[key] = np.asarray([str(s) for s in src[key]])
    for key in ("pca_std",):
        if key in src:
            out[key] = np.asarray(src[key], dtype=np.float32)
    if "vertex_part_fine" in src:
        names = [str(s) for s in src["part_names_fine"]]
        lut = np.array([CANONICAL_PARTS.index(canonical_part_name(n)) for n in names], dtype=np.uint8)
        out["vertex_part_fine"] = lut[np.asarray(src["vertex_part_fine"], dtype=np.int64)]
        out["part_names_fine"] = np.asarray(CANONICAL_PARTS)
    return out


def check_roundtrip(src: dict, out: dict) -> None:
    for key in ("weights", "J_regressor", "coco_regressor"):
        if key not in src:
            continue
        rows, cols = out[f"{key}_csr_shape"]
        dense = np.zeros((rows, cols), np.float32)
        ip, ix, d = out[f"{key}_csr_indptr"], out[f"{key}_csr_indices"], out[f"{key}_csr_data"]
        for r in range(rows):
            dense[r, ix[ip[r]:ip[r + 1]]] = d[ip[r]:ip[r + 1]]
        err = np.abs(dense - np.asarray(src[key], np.float32)).max()
        assert err == 0.0, (key, err)


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    with np.load(sys.argv[1], allow_pickle=False) as z:
        src = {k: z[k] for k in z.files}
    out = pack(src)
    check_roundtrip(src, out)
    np.savez_compressed(sys.argv[2], **out)
    print(f"wrote {sys.argv[2]}: " + ", ".join(f"{k}{list(v.shape)}" for k, v in out.items()))


if __name__ == "__main__":
    main()
