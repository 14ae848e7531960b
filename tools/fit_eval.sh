#!/usr/bin/env bash
# Fitter measurements on ground-truth-first synthetic clouds (3 cameras, σ = 5 mm, 3 % wrong
# labels, 2 % outliers): the default method, the optimiser comparison and the ablations.
# Usage: tools/fit_eval.sh [N persons=20] [out dir=/tmp/fit_eval]  (needs a release build)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${CARGO_TARGET_DIR:-$here/target}/release/bodyfuse"
n="${1:-20}"; out="${2:-/tmp/fit_eval}"; mkdir -p "$out"
run() { # name, extra args..., optional yaml via FIT_YAML
  local name="$1"; shift
  local cfg=()
  if [ -n "${FIT_YAML:-}" ]; then printf "%b" "$FIT_YAML" > "$out/$name.yaml"; cfg=(--config "$out/$name.yaml"); fi
  "$bin" fit --synthetic "$n" --model "$here/models/anny/anny.npz" --out "$out/$name" "${cfg[@]}" "$@" > /dev/null
  python3 - "$out/$name/metrics.json" "$name" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))["summary"]
m = lambda k, s="median": d[k][s]
print(f"{sys.argv[2]:<28} fitted {d['persons_fitted']:>2}/{d['persons']:<2} V2V med {m('v2v_mm'):6.1f} mean {m('v2v_mm','mean'):6.1f} max {m('v2v_mm','max'):6.1f} | "
      f"J2J med {m('j2j_mm'):5.1f} mean {m('j2j_mm','mean'):5.1f} | PA {m('pa_mpjpe_mm'):5.1f} | V2V/√3-RMS {m('v2v_segfit_rms_per_coordinate_mm'):5.1f} | "
      f"cpu {m('fit_cpu_ms'):6.1f} ms wall {m('fit_ms'):6.1f} ms | it {m('iterations'):4.0f} | mIoU {m('miou_before'):.3f}->{m('miou_refined'):.3f} | "
      f"p2v {m('completed_p2v_mean_mm'):4.1f} v2p {m('completed_v2p_mean_mm'):4.1f} mm")
PY
}
FIT_YAML="" run default
FIT_YAML="" run no_sides --drop-sides
FIT_YAML="" run adam_60it --optimiser adam
FIT_YAML="outer_iterations: 20\ninner_iterations: 10\n" run adam_200it --optimiser adam
FIT_YAML="" run ablation_no_parts --ablation no-parts
FIT_YAML="" run ablation_no_centroid_init --ablation no-centroid-init
FIT_YAML="" run ablation_centroid_only --ablation centroid-only
FIT_YAML="kernel: l2\n" run kernel_l2
FIT_YAML="kernel: geman_mc_clure\n" run kernel_geman_mcclure
FIT_YAML="residual: point_to_vertex\n" run point_to_vertex
FIT_YAML="shape_reg_weight: 1.0e-4\n" run shape_prior_strong
FIT_YAML="bidirectional_weight: 0.3\n" run bidirectional
FIT_YAML="fit_betas: false\n" run no_betas
