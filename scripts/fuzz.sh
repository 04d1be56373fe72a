#!/usr/bin/env bash
# Fuzzing mouthpose-kernel with cargo-fuzz (libFuzzer), the workspace in fuzz/.
#
#   scripts/fuzz.sh smoke [SECONDS=30]   seed-corpus check, build every target, run each
#                                        SECONDS; fails on any crash (CI)
#   scripts/fuzz.sh long  [SECONDS=600]  the same, then a Markdown table for docs/RELIABILITY.md
#   scripts/fuzz.sh run TARGET [SECONDS] one target (a scratch corpus, as above)
#
# Each target runs on a scratch copy of its committed corpus (fuzz/corpus/<target>), so the
# committed seeds never grow; the scratch copies are in fuzz/scratch/ (git-ignored) and are
# removed afterwards. A crash, panic, leak, out-of-memory or an input slower than
# FUZZ_INPUT_TIMEOUT_S (default 10 s: the iteration caps) stops its target, is saved in
# fuzz/artifacts/<target>/ and makes the script fail. Targets run one at a time.
#
# Needs cargo-fuzz (installed with `cargo install cargo-fuzz --locked` when missing) and a
# nightly toolchain (`rustup toolchain install nightly --profile minimal` when missing). If no
# nightly can be installed, the stable toolchain is used with RUSTC_BOOTSTRAP=1 (it ships the
# sanitizer runtimes), and the script says so.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
FUZZ=$ROOT/fuzz
TARGETS=(wire_decode service_session voxel_grid fit_plane fit_quadric fit_ellipse fit_circle pipeline)
INPUT_TIMEOUT_S=${FUZZ_INPUT_TIMEOUT_S:-10}
RSS_LIMIT_MB=${FUZZ_RSS_LIMIT_MB:-2048}

log() { printf '\n==> %s\n' "$*" >&2; }
die() { printf 'fuzz.sh: %s\n' "$*" >&2; exit 1; }

TOOLCHAIN=(+nightly)
setup() {
    command -v cargo >/dev/null || die "cargo not found: install Rust (rustup) first"
    if ! cargo fuzz --version >/dev/null 2>&1; then
        log "installing cargo-fuzz"
        cargo install cargo-fuzz --locked
    fi
    if ! rustup run nightly rustc --version >/dev/null 2>&1; then
        log "installing the nightly toolchain"
        if ! rustup toolchain install nightly --profile minimal; then
            log "NOTE: no nightly toolchain could be installed; using stable with RUSTC_BOOTSTRAP=1"
            TOOLCHAIN=()
            export RUSTC_BOOTSTRAP=1
        fi
    fi
    log "toolchain: $(cargo "${TOOLCHAIN[@]}" --version), $(cargo fuzz --version)"
}

build() {
    log "building every fuzz target (release, debug assertions and overflow checks on)"
    (cd "$FUZZ" && cargo "${TOOLCHAIN[@]}" fuzz build -O -a) >&2
}

seeds() {
    log "checking the committed seed corpora against their generator"
    (cd "$FUZZ" && cargo "${TOOLCHAIN[@]}" test --lib) >&2
}

# run_one TARGET SECONDS -> prints "target seconds executions exec_per_s corpus crashes"
run_one() {
    local target=$1 seconds=$2
    [[ -d $FUZZ/corpus/$target ]] || die "no committed corpus for $target"
    local scratch=$FUZZ/scratch/$target
    rm -rf "$scratch"
    mkdir -p "$scratch/corpus" "$FUZZ/artifacts/$target"
    cp "$FUZZ/corpus/$target/"* "$scratch/corpus/"
    local log=$FUZZ/scratch/$target.log
    log "fuzzing $target for ${seconds} s ($(ls "$scratch/corpus" | wc -l) seeds)"
    local rc=0
    (cd "$FUZZ" && cargo "${TOOLCHAIN[@]}" fuzz run -O -a "$target" "$scratch/corpus" -- \
        -max_total_time="$seconds" -timeout="$INPUT_TIMEOUT_S" -rss_limit_mb="$RSS_LIMIT_MB" \
        -print_final_stats=1 -artifact_prefix="$FUZZ/artifacts/$target/") >"$log" 2>&1 || rc=$?
    local execs secs corpus
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    secs=$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' "$log" | tail -1)
    corpus=$(ls "$scratch/corpus" | wc -l)
    if [[ $rc -ne 0 || -z $execs ]]; then
        tail -n 60 "$log" >&2
        echo "$target ${secs:-?} ${execs:-?} ? $corpus 1"
        printf 'fuzz.sh: %s FAILED (exit %s); log %s, artifacts in fuzz/artifacts/%s/\n' \
            "$target" "$rc" "$log" "$target" >&2
        return 1
    fi
    rm -rf "$scratch"
    rm -f "$log"
    echo "$target ${secs:-$seconds} $execs $((execs / (${secs:-$seconds} > 0 ? ${secs:-$seconds} : 1))) $corpus 0"
}

campaign() {
    local seconds=$1 table=$2
    setup
    seeds
    build
    local results=() failed=0 line
    for t in "${TARGETS[@]}"; do
        if line=$(run_one "$t" "$seconds"); then :; else failed=1; fi
        results+=("$line")
        read -r name secs execs rate corpus crashes <<<"$line"
        printf '%-16s %6s s %12s executions %9s exec/s  corpus %5s  crashes %s\n' \
            "$name" "$secs" "$execs" "$rate" "$corpus" "$crashes" >&2
    done
    if [[ $table == yes ]]; then
        echo
        echo "| target | seconds | executions | exec/s | corpus size | crashes |"
        echo "| --- | ---: | ---: | ---: | ---: | ---: |"
        for line in "${results[@]}"; do
            read -r name secs execs rate corpus crashes <<<"$line"
            echo "| \`$name\` | $secs | $execs | $rate | $corpus | $crashes |"
        done
    fi
    rmdir "$FUZZ/scratch" 2>/dev/null || true
    [[ $failed -eq 0 ]] || die "a fuzz target failed (see above)"
    # The artifact directories stay empty when nothing crashed.
    find "$FUZZ/artifacts" -type d -empty -delete 2>/dev/null || true
    log "fuzzing: every target ran ${seconds} s without a crash"
}

case "${1:-}" in
    smoke) campaign "${2:-30}" no ;;
    long) campaign "${2:-600}" yes ;;
    run)
        [[ -n ${2:-} ]] || die "usage: scripts/fuzz.sh run TARGET [SECONDS]"
        setup
        (cd "$FUZZ" && cargo "${TOOLCHAIN[@]}" fuzz build -O -a "$2")
        run_one "$2" "${3:-60}"
        ;;
    *)
        sed -n '2,8p' "$0" >&2
        exit 2
        ;;
esac
