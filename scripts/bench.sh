#!/usr/bin/env bash
# Host benchmark, ours against the paper's own stack, in one command (docs/BENCHMARKS.md):
#  1. sets up the peer's venv (target/peer-venv, scripts/peer/requirements.txt) if needed;
#  2. writes the benchmark scenes (synthetic D405 frames of ~1k, 3k, 10k and 50k valid masked
#     pixels, every mouth state) with `cargo bench --bench compare -- --write-scenes`;
#  3. times our pipeline (robust and paper modes) and the Python peer (numpy + Open3D
#     voxel_down_sample + numpy least squares, one BLAS thread) on the same files, end to end
#     (depth + mask to posture, compute only), alternating the two sides for ROUNDS rounds;
#  4. prints the comparison table (ratio = peer / ours) and the linearity figures, and draws
#     the plots (docs/figures/bench_scaling.png, bench_ratio.png; bench_stages.png with
#     --stages).
#
#   scripts/bench.sh                 # about 6 minutes after the build
#   scripts/bench.sh --quick         # shorter budgets, one round (about 2 minutes)
#   scripts/bench.sh --stages        # also the criterion benches (stages, end_to_end)
#
# Options: --quick, --stages, --rounds N (default 2), --voxels LIST (default 0,1,2,3),
# --sizes LIST (default 1000,3000,10000,50000), --figures DIR (default docs/figures),
# --out DIR (default $CARGO_TARGET_DIR or target, /bench). Needs python3 (3.11, with venv)
# and network access to PyPI the first time (for the venv). The report is $OUT/report.md.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

quick=0
stages=0
rounds=2
voxels=0,1,2,3
sizes=1000,3000,10000,50000
figures=$root/docs/figures
target_dir=${CARGO_TARGET_DIR:-$root/target}
out=$target_dir/bench
venv=$root/target/peer-venv
while [ $# -gt 0 ]; do
    case $1 in
        --quick) quick=1; rounds=1 ;;
        --stages) stages=1 ;;
        --rounds) rounds=$2; shift ;;
        --voxels) voxels=$2; shift ;;
        --sizes) sizes=$2; shift ;;
        --figures) figures=$2; shift ;;
        --out) out=$2; shift ;;
        *) echo "bench: unknown option $1 (see the header of $0)" >&2; exit 2 ;;
    esac
    shift
done
mkdir -p "$out"

# 1. The peer's venv: (re)built when missing or when requirements.txt changed.
req=$root/scripts/peer/requirements.txt
stamp=$venv/.requirements.sha256
want=$(sha256sum "$req" | cut -d' ' -f1)
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    echo "bench: setting up $venv (numpy, open3d, matplotlib) ..."
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet -r "$req"
    echo "$want" >"$stamp"
fi
py=$venv/bin/python

# What is measured: the commit, and whether the kernel or host sources differ from it.
dirty=$(git diff --quiet HEAD -- kernel host-bridge/src 2>/dev/null || echo ' + uncommitted changes to kernel/ or host-bridge/src/')
commit="$(git rev-parse --short HEAD 2>/dev/null || echo unknown)$dirty"

# 2. The scenes, once per run (deterministic: same files every time).
cargo build --release -p mouthpose --benches --quiet
cargo bench -p mouthpose --bench compare --quiet -- --write-scenes "$out/scenes" --sizes "$sizes"

# 3. Both sides on the same files, alternating. One thread each: ours is single-threaded;
# the peer gets one BLAS/OpenMP thread. OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE (set on some
# machines for old OpenBLAS builds) slow a current numpy: unset for the peer's command only.
budget=()
[ $quick = 1 ] && budget=(--quick)
ours_files=()
peer_files=()
for r in $(seq 1 "$rounds"); do
    echo "bench: round $r of $rounds: ours"
    cargo bench -p mouthpose --bench compare --quiet -- --scenes "$out/scenes" \
        --voxels "$voxels" --sizes "$sizes" --out "$out/ours_$r.json" "${budget[@]}" >"$out/ours_$r.txt"
    ours_files+=("$out/ours_$r.json")
    echo "bench: round $r of $rounds: peer"
    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE \
        OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 \
        "$py" scripts/peer/peer.py "$out/scenes" --voxels "$voxels" --sizes "$sizes" \
        --out "$out/peer_$r.json" --breakdown "${budget[@]}" >"$out/peer_$r.txt"
    peer_files+=("$out/peer_$r.json")
done

# Optional: the criterion benches (per stage, and end to end per mode and voxel size).
if [ $stages = 1 ]; then
    crit=()
    [ $quick = 1 ] && crit=(--quick)
    cargo bench -p mouthpose --bench stages --bench end_to_end -- "${crit[@]}"
fi

# 4. Table, linearity, plots.
{
    echo "machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'), $(uname -sr)"
    echo "date: $(date -u '+%Y-%m-%d %H:%M UTC'), load average at the end: $(cut -d' ' -f1-3 /proc/loadavg)"
    echo "rustc: $(rustc --version)"
    echo "commit: $commit"
} | tee "$out/machine.txt"
crit_dir=()
[ $stages = 1 ] && crit_dir=(--criterion "$target_dir/criterion")
"$py" scripts/peer/report.py --ours "${ours_files[@]}" --peer "${peer_files[@]}" \
    "${crit_dir[@]}" --md "$out/report.md" --figures "$figures"
echo "bench: report in $out/report.md, plots in $figures/bench_*.png"
