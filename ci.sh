#!/usr/bin/env bash
# mouthpose CI / developer script. One entry point, subcommands like smoltcp's ci.sh.
#
#   ./ci.sh test     everything CI runs: setup, format, lints, MCU builds, all tests
#   ./ci.sh setup    install what the tests need (rustup targets, rustfmt/clippy)
#   ./ci.sh check    cargo fmt --check and clippy -D warnings (host and thumbv7em)
#   ./ci.sh mcu      build the kernel for thumbv7em-none-eabihf, no features and each feature
#   ./ci.sh unit     cargo test for the whole workspace
#   ./ci.sh demo     the README demo: mouthpose fit on the bundled samples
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
}

check() {
    log "check: rustfmt"
    cargo fmt --all -- --check
    log "check: clippy (host, all targets)"
    cargo clippy --workspace --all-targets --locked -- -D warnings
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

unit() {
    log "unit: cargo test (workspace, release: the property tests run many fits)"
    cargo test --workspace --release --locked
}

demo() {
    log "demo: mouthpose fit samples/*"
    cargo run --release --locked -p mouthpose -- fit samples/*/
}

case "${1:-test}" in
    setup) setup ;;
    check) setup; check ;;
    mcu) setup; mcu ;;
    unit) unit ;;
    demo) demo ;;
    test) setup; check; mcu; unit; demo ;;
    *) echo "usage: $0 [test|setup|check|mcu|unit|demo]" >&2; exit 2 ;;
esac
