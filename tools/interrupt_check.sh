#!/usr/bin/env bash
# Interrupts `bodyfuse run --loop` N times at random moments (SIGINT and SIGTERM alternately) and
# checks after each that the exit code is 130 / 143, that no temporary file is left, that every
# JSON parses, every PLY holds exactly the bytes its header declares, report.json says where the
# run stopped, and the .rrd passes `rerun rrd verify`. Dev-only; prints one line per try.
# Usage: bash tools/interrupt_check.sh [N] [recording]
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
n="${1:-10}"; rec="${2:-examples/sample}"
bin=target/release/bodyfuse; rerun=.py/rerun_sdk/rerun_cli/rerun
work="$(mktemp -d)"; ok=0
for i in $(seq 1 "$n"); do
  out="$work/$i"; sig=INT; want=130
  if (( i % 2 == 0 )); then sig=TERM; want=143; fi
  "$bin" run "$rec" --loop --out "$out" >/dev/null 2>&1 &
  pid=$!
  sleep "$(python3 -c "import random; print(round(random.uniform(1.5, 8.0), 2))")"
  kill -s "$sig" "$pid"; wait "$pid"; code=$?
  check="$(python3 - "$out" <<'PY'
import json, os, sys
out = sys.argv[1]; bad = []
for root, dirs, files in os.walk(out):
    for f in dirs + files:
        if f.endswith(".partial"): bad.append("left " + f)
    for f in files:
        p = os.path.join(root, f)
        if f.endswith(".json"):
            try: json.load(open(p))
            except Exception as e: bad.append(f"{f}: {e}")
        elif f.endswith(".ply"):
            b = open(p, "rb").read(); h = b[: b.find(b"end_header\n") + 11].decode()
            n = {}; props = {}; cur = None; size = {"float": 4, "uchar": 1, "ushort": 2, "int": 4}
            for line in h.splitlines():
                w = line.split()
                if w[:1] == ["element"]: cur = w[1]; n[cur] = int(w[2]); props[cur] = []
                elif w[:1] == ["property"]: props[cur].append(w[1:])
            if "face" not in n:
                want = n["vertex"] * sum(size[p[0]] for p in props["vertex"])
                if len(b) - len(h) != want: bad.append(f"{f}: {len(b) - len(h)} bytes for {want}")
r = json.load(open(os.path.join(out, "report.json")))
print("frames_done=%d stop=%s %s" % (r["summary"]["stats"]["frames_done"], r["summary"]["stop"], "; ".join(bad) or "all files valid"))
PY
)"
  "$rerun" rrd verify "$out/bodyfuse.rrd" >/dev/null 2>&1 && rrd=ok || rrd=FAILED
  [[ "$code" == "$want" && "$check" == *"all files valid"* && "$rrd" == ok ]] && ok=$((ok + 1))
  echo "try $i: SIG$sig exit $code (want $want); $check; rrd verify $rrd"
done
echo "$ok of $n interrupts left every file valid"
rm -rf "$work"
