#!/usr/bin/env bash
# End to end under QEMU: the firmware (firmware-example/, the kernel's protocol service on
# USART1) boots on QEMU's netduinoplus2 in `serve` mode with its UART on a pty, and
# `mouthpose stream` sends it synthetic scenes of every state, as depth frames and as clouds;
# the device's answers must equal `mouthpose fit --json --capacity 4096` (same state, normals
# within 1e-3, same point counts). The checks are the Rust test host-bridge/tests/qemu_e2e.rs;
# this script checks the tools, builds the firmware and runs that test. It also prints what
# each frame cost the firmware (instructions under -icount shift=0, stack high-water).
#
#   scripts/qemu-e2e.sh
#
# Installs nothing: a missing tool is named with the command that installs it (exit 127).
# Everything is bounded: the firmware build (E2E_BUILD_TIMEOUT, default 900 s), the test
# (E2E_TEST_TIMEOUT, default 1200 s), and inside the test QEMU (`timeout`) and each command.
# CARGO_TARGET_DIR applies to the host build only; the firmware always builds into
# firmware-example/target.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

TARGET=thumbv7em-none-eabihf
FW_DIR=$root/firmware-example
ELF=$FW_DIR/target/$TARGET/release/mouthpose-firmware-example

missing=0
need() { # need TOOL HOW
    if ! command -v "$1" >/dev/null 2>&1; then
        echo "qemu-e2e: $1 not found; install it with: $2" >&2
        missing=1
    fi
}
need cargo "rustup (https://rustup.rs)"
need qemu-system-arm "apt-get update && apt-get install -y qemu-system-arm"
need timeout "apt-get install -y coreutils"
need stdbuf "apt-get install -y coreutils"
need kill "apt-get install -y procps"
if [ -z "${DEFMT_PRINT:-}" ] && ! command -v defmt-print >/dev/null 2>&1 &&
    [ ! -x "${CARGO_HOME:-$HOME/.cargo}/bin/defmt-print" ]; then
    echo "qemu-e2e: defmt-print not found; install it with: cargo install defmt-print --locked" >&2
    missing=1
fi
if command -v rustup >/dev/null 2>&1 && ! rustup target list --installed | grep -qx "$TARGET"; then
    echo "qemu-e2e: Rust target $TARGET missing; install it with: rustup target add $TARGET" >&2
    missing=1
fi
[ "$missing" -eq 0 ] || exit 127

echo "==> qemu-e2e: firmware: cargo build --release --locked (firmware-example/)"
(
    cd "$FW_DIR"
    # The default 4,096-cell grid (the test passes --capacity 4096), the firmware's own target
    # directory, and none of the host's rustflags.
    env -u MOUTHPOSE_FW_GRID_CELLS -u CARGO_TARGET_DIR -u CARGO_BUILD_TARGET_DIR -u RUSTFLAGS \
        -u CARGO_ENCODED_RUSTFLAGS \
        timeout -k 10 "${E2E_BUILD_TIMEOUT:-900}" cargo build --release --locked --target-dir "$FW_DIR/target"
)
[ -f "$ELF" ] || { echo "qemu-e2e: the firmware build did not produce $ELF" >&2; exit 1; }
if command -v llvm-size >/dev/null 2>&1; then
    llvm-size -B "$ELF" | sed 's/^/    /'
fi

echo "==> qemu-e2e: cargo test --release -p mouthpose --test qemu_e2e -- --nocapture"
MOUTHPOSE_FIRMWARE_ELF=$ELF timeout -k 10 "${E2E_TEST_TIMEOUT:-1200}" \
    cargo test --release --locked -p mouthpose --test qemu_e2e -- --nocapture
