#!/usr/bin/env bash
# The firmware figures of docs/BENCHMARKS.md: flash, static RAM, stack high-water and
# instructions per frame (the `bench` mode under QEMU, -icount shift=0, TIM2), for voxel grids
# of 1,024 / 2,048 / 4,096 / 8,192 cells (MOUTHPOSE_FW_GRID_CELLS) and for opt-level "s" (the
# release profile) and 3. Each variant builds into its own target directory under
# ${FIGURES_TARGET:-target/figures}, so the default build is left alone.
#
#   ./figures.sh              all variants (about 3 minutes on 2 cores, warm dependencies)
#   ./figures.sh 4096:s       only the named variants (CELLS:OPT)
#
# Prints one line per variant; a variant that does not link (the grid does not fit RAM) says
# so with the linker's own words. Needs what qemu-run.sh needs, and llvm-size.
set -euo pipefail
cd "$(dirname "$0")"
command -v llvm-size >/dev/null 2>&1 || {
    echo "figures.sh: llvm-size not found; install it with: apt-get install -y llvm" >&2
    exit 127
}
TARGET=thumbv7em-none-eabihf
out_root=${FIGURES_TARGET:-target/figures}
variants=("$@")
[ ${#variants[@]} -gt 0 ] || variants=(1024:s 2048:s 4096:s 8192:s 4096:3)

printf '%-7s %-3s %8s %8s %8s %8s %10s %12s %10s %s\n' cells opt text data bss stack_st stack_bench instr/frame begin "selftest / bench"
for v in "${variants[@]}"; do
    cells=${v%%:*}
    opt=${v##*:}
    dir=$out_root/cells$cells-opt$opt
    elf=$dir/$TARGET/release/mouthpose-firmware-example
    mkdir -p "$dir"
    if ! MOUTHPOSE_FW_GRID_CELLS=$cells CARGO_PROFILE_RELEASE_OPT_LEVEL=$opt \
        timeout 900 cargo build --release --locked --target-dir "$dir" >"$dir.build.log" 2>&1; then
        why=$(grep -o "section '[.a-z]*' will not fit in region '[A-Z]*': overflowed by [0-9]* bytes" "$dir.build.log" | head -n 1 || true)
        printf '%-7s %-3s does not build: %s (%s)\n' "$cells" "$opt" "${why:-see $dir.build.log}" "$dir.build.log"
        continue
    fi
    read -r text data bss _ < <(llvm-size -B "$elf" | tail -n 1)
    log=$dir.bench.log
    set +e
    QEMU_TIMEOUT=300 ./qemu-run.sh "$elf" bench 4 >"$log" 2>&1
    status=$?
    set -e
    stack_st=$(grep -o 'used_bytes: [0-9]*' "$log" | head -n 1 | grep -o '[0-9]*' || echo -)
    stack_bench=$(grep -o 'used_bytes: [0-9]*' "$log" | tail -n 1 | grep -o '[0-9]*' || echo -)
    instr=$(grep -o '[0-9]* instructions/frame (TIM2' "$log" | cut -d' ' -f1 || echo -)
    begin=$(grep -o 'begin (grid reset) [0-9]*' "$log" | grep -o '[0-9]*$' || echo -)
    verdict=$(grep -o 'selftest: \(PASS\|FAIL\)[^=]*' "$log" | head -n 1 | cut -c1-48 || true)
    failed=$(grep -o '[0-9]* failed' "$log" | head -n 1 || true)
    printf '%-7s %-3s %8s %8s %8s %8s %10s %12s %10s %s\n' "$cells" "$opt" "$text" "$data" "$bss" \
        "$stack_st" "$stack_bench" "$instr" "$begin" "${verdict:-?} / ${failed:-?}, exit $status"
done
