#!/usr/bin/env bash
# Do two builds of mouthpose give the same estimates? Runs `fit --json` of both binaries on
# every scene of the given synth directories (each state given, both modes), drops the
# timings, and reports the scenes whose output differs and by how many degrees the normal
# moved (0 for a difference elsewhere, e.g. in a flag or the last bit of a metric).
#
#   scripts/diag/compare_fits.sh BEFORE_BIN AFTER_BIN DIR...      # VOXEL=1 (default), MODES="robust paper"
#
# Exit status 0 when every output is identical, 1 otherwise. The eighth session checked its
# instruction cuts with it (docs/BENCHMARKS.md).
set -euo pipefail
[ $# -ge 3 ] || { sed -n 2,10p "$0" >&2; exit 2; }
before=$1 after=$2
shift 2
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for side in before after; do
    bin=${!side}
    for dir in "$@"; do
        for state in closed half_open open; do
            ls -d "$dir/${state}"_*/ >/dev/null 2>&1 || continue
            for mode in ${MODES:-robust paper}; do
                "$bin" fit --json --voxel "${VOXEL:-1}" --mode "$mode" --state "${state/_/-}" \
                    "$dir/${state}"_*/ 2>/dev/null | sed "s|^|$mode\t|" || true
            done
        done
    done >"$tmp/$side.ndjson"
done
python3 - "$tmp/before.ndjson" "$tmp/after.ndjson" <<'PY'
import json, math, sys

def load(path):
    out = {}
    for line in open(path):
        mode, text = line.rstrip("\n").split("\t", 1)
        j = json.loads(text)
        j.pop("timing_us", None)
        out[(mode, j["input"])] = j
    return out

a, b = load(sys.argv[1]), load(sys.argv[2])
changed = 0
for key in sorted(set(a) | set(b)):
    x, y = a.get(key), b.get(key)
    if x == y:
        continue
    changed += 1
    moved = ""
    if x and y and x.get("ok") and y.get("ok"):
        d = sum(p * q for p, q in zip(x["normal"], y["normal"]))
        moved = f"normal moved {math.degrees(math.acos(max(-1.0, min(1.0, d)))):.4f} deg"
    else:
        moved = f"ok {x and x.get('ok')} -> {y and y.get('ok')}"
    print(f"{key[0]:6s} {key[1]}: {moved}")
print(f"compare_fits: {len(a)} outputs, {changed} differ")
sys.exit(1 if changed else 0)
PY
