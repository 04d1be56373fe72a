#!/usr/bin/env bash
# mouthpose CI / developer script. One entry point, subcommands like smoltcp's ci.sh.
#
#   ./ci.sh test     everything CI runs: setup, format, lints, MCU builds, all tests
#   ./ci.sh setup    install what the tests need (rustup target, rustfmt/clippy, QEMU, defmt-print)
#   ./ci.sh check    cargo fmt --check and clippy -D warnings (host and thumbv7em)
#   ./ci.sh mcu      build the kernel for thumbv7em-none-eabihf, no features and each feature
#   ./ci.sh unit     cargo test for the whole workspace (includes the QEMU end-to-end test)
#   ./ci.sh demo     the README demo: mouthpose fit on the bundled samples
#   ./ci.sh firmware the STM32F405 firmware: fmt, clippy, build, qemu-selftest.sh under QEMU
#   ./ci.sh fuzz     every cargo-fuzz target (fuzz/, nightly) built and run for 30 s each
set -euo pipefail
cd "$(dirname "$0")"

MCU_TARGET=thumbv7em-none-eabihf

log() { printf '\n==> %s\n' "$*"; }

setup() {
    log "setup: rustup components and targets"
    command -v cargo >/dev/null || { echo "cargo not found: install Rust (rustup) first" >&2; exit 1; }
    rustup component add rustfmt clippy >/dev/null
    if ! rustup target list --installed | grep -qx "$MCU_TARGET"; then
        rustup target add "$MCU_TARGET"
    fi
    tools
}

check() {
    log "check: rustfmt"
    cargo fmt --all -- --check
    log "check: clippy (host, all targets)"
    cargo clippy --workspace --all-targets --locked -- -D warnings
    log "check: clippy (host with the development feature trace)"
    cargo clippy -p mouthpose --features trace --locked -- -D warnings
    log "check: clippy (kernel on $MCU_TARGET, no default features, and with all features)"
    cargo clippy -p mouthpose-kernel --target "$MCU_TARGET" --no-default-features --locked -- -D warnings
    cargo clippy -p mouthpose-kernel --target "$MCU_TARGET" --no-default-features --features defmt,serde,wire --locked -- -D warnings
}

mcu() {
    for features in "" "defmt" "serde" "wire" "defmt,serde,wire"; do
        log "mcu: kernel for $MCU_TARGET, features [${features}]"
        cargo build -p mouthpose-kernel --target "$MCU_TARGET" --no-default-features --features "$features" --locked
    done
}

UNIT_LOG=target/ci-unit.log

unit() {
    log "unit: cargo test (workspace, release: the property tests run many fits)"
    mkdir -p target
    # The property tests draw the same cases on every CI run (a gate must not pass or fail by
    # luck); set PROPTEST_RNG_SEED to another value, or run `cargo test` without it, to explore
    # (MOUTHPOSE_PROPTEST_CASES raises the case counts; docs/DEVELOPING.md).
    PROPTEST_RNG_SEED=${PROPTEST_RNG_SEED:-20261212} \
        cargo test --workspace --release --locked 2>&1 | tee "$UNIT_LOG"
}

# The totals of every `test result:` line of the unit run, as one plain closing line.
summary() {
    [ -f "$UNIT_LOG" ] || return 0
    awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i) ~ /^passed;?$/) p += $(i-1); if ($(i) ~ /^failed;?$/) f += $(i-1) } }
         END { printf "\nci: %d passed, %d failed\n", p, f }' "$UNIT_LOG"
}

# ---- firmware: firmware-example/ under QEMU (netduinoplus2) ---------------------------------
# Installs qemu-system-arm (apt-get) and defmt-print (cargo install) if missing, builds the
# firmware, runs firmware-example/qemu-selftest.sh (boot self-test, bench, fault, panic,
# Hello -> Info on the pty) and scripts/qemu-e2e.sh (host-bridge/tests/qemu_e2e.rs: `mouthpose
# stream` to the firmware equals `mouthpose fit --capacity 4096`). Every step is under
# `timeout`; about 2 minutes on a warm cache (a first `cargo install defmt-print` adds ~3).
tools() {
    log "setup: Debian packages (qemu-system-arm, fonts-dejavu-core) and defmt-print"
    # qemu-system-arm: the firmware under QEMU; fonts-dejavu-core: the font `--figure` draws with.
    local missing=()
    command -v qemu-system-arm >/dev/null 2>&1 || missing+=(qemu-system-arm)
    [ -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || missing+=(fonts-dejavu-core)
    if [ ${#missing[@]} -gt 0 ]; then
        local sudo=""
        [ "$(id -u)" -eq 0 ] || sudo=sudo
        timeout 600 $sudo apt-get update
        DEBIAN_FRONTEND=noninteractive timeout 600 $sudo apt-get install -y --no-install-recommends "${missing[@]}"
    fi
    qemu-system-arm --version | head -n 1
    if ! command -v defmt-print >/dev/null 2>&1 && [ ! -x "${CARGO_HOME:-$HOME/.cargo}/bin/defmt-print" ]; then
        timeout 900 cargo install defmt-print --locked
    fi
}

firmware() {
    log "firmware: clippy and build (firmware-example/, $MCU_TARGET)"
    (
        cd firmware-example
        timeout 300 cargo fmt -- --check
        timeout 900 cargo clippy --release --locked -- -D warnings
        timeout 900 cargo build --release --locked
        # The kernel has no panic path with a formatted float: one (an `f32::clamp` on computed
        # bounds) once pulled core::fmt's float printing in, 15 KB of flash out of the 128 KiB.
        if grep -aq float_to_decimal_common target/thumbv7em-none-eabihf/release/mouthpose-firmware-example; then
            echo "firmware: core::fmt float formatting is linked in: a panic message formats an f32 (look for clamp / unwrap / expect / assert in the kernel)" >&2
            exit 1
        fi
        # Nor any f64 arithmetic: the M4F's FPU is single precision, so each f64 operation is a
        # software routine (libm's sinf, cosf and hypotf once pulled 5 KB of them in; the
        # kernel's math::sin_cos and math::hypot stay in f32).
        if grep -aq -e __aeabi_dadd -e __aeabi_dmul -e __aeabi_f2d target/thumbv7em-none-eabihf/release/mouthpose-firmware-example; then
            echo "firmware: software f64 arithmetic is linked in (an f64 operation, or a libm function that computes in f64: use mouthpose_kernel::math)" >&2
            exit 1
        fi
        # Nor 64-bit division (the bench's tick arithmetic once linked __aeabi_uldivmod: 0.9 KiB
        # of flash for three divisions in its logging; firmware-example/src/measure.rs).
        if grep -aq __aeabi_uldivmod target/thumbv7em-none-eabihf/release/mouthpose-firmware-example; then
            echo "firmware: 64-bit division is linked in (a u64 / or %: divide in 32 bits, as measure::div_u32 does)" >&2
            exit 1
        fi
    )
    log "firmware: qemu-selftest.sh"
    timeout 600 firmware-example/qemu-selftest.sh
    # The QEMU end-to-end test (host-bridge/tests/qemu_e2e.rs) runs in `unit` with every other
    # test; scripts/qemu-e2e.sh runs it alone.
}
# ---- end firmware ----------------------------------------------------------------------------

# ---- fuzz: fuzz/ (own workspace, nightly cargo fuzz) -------------------------------------------
# scripts/fuzz.sh installs cargo-fuzz and the nightly toolchain when missing, builds every
# target, runs each for FUZZ_SECONDS (default 30) on a scratch copy of its committed corpus, and
# fails on any crash, panic, leak, out-of-memory or slow input (saved in fuzz/artifacts/).
fuzz() {
    log "fuzz: rustfmt and clippy (fuzz/ is its own workspace)"
    (
        cd fuzz
        timeout 300 cargo fmt -- --check
        timeout 900 cargo clippy --all-targets --locked -- -D warnings
    )
    log "fuzz: every target for ${FUZZ_SECONDS:-30} s (scripts/fuzz.sh smoke)"
    timeout 2400 scripts/fuzz.sh smoke "${FUZZ_SECONDS:-30}"
}

demo() {
    log "demo: mouthpose fit samples/*"
    cargo run --release --locked -p mouthpose -- fit samples/*/
}

case "${1:-test}" in
    setup) setup ;;
    check) setup; check ;;
    mcu) setup; mcu ;;
    unit) unit; summary ;;
    demo) demo ;;
    firmware) setup; firmware ;;
    fuzz) fuzz ;;
    test) setup; check; mcu; unit; firmware; fuzz; demo; summary ;;
    *) echo "usage: $0 [test|setup|check|mcu|unit|demo|firmware|fuzz]" >&2; exit 2 ;;
esac
