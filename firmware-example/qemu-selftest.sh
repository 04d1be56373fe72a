#!/usr/bin/env bash
# Builds the firmware, boots it under QEMU (netduinoplus2, always under `timeout`) and checks
# what its defmt log and its UART say. Installs nothing: it names what is missing and how to
# install it, and exits 127.
#
#   ./qemu-selftest.sh            all checks
#   ./qemu-selftest.sh selftest   only the boot self-test
#   ./qemu-selftest.sh hello      only the UART check
#
# Checks:
#   selftest  exit 0 and "selftest: PASS" (the kernel's estimate of the synthetic mouth)
#   bench     two runs of `bench 3` print the same instructions/frame, and exit 0
#   fault     a deliberate bus fault ends in the HardFault handler: its log line, exit 1
#   panic     a deliberate panic is logged and exits 1
#   hello     `serve` answers the protocol's Hello with Info through USART1 and QEMU's pty
#             (docs/PROTOCOL.md's exact bytes: protocol 2, firmware 0.1.0, stm32f405, 4096 cells)
# The last line is "N passed, M failed"; the exit status is non-zero if any check failed.
set -euo pipefail
cd "$(dirname "$0")"

TARGET=thumbv7em-none-eabihf
ELF=target/$TARGET/release/mouthpose-firmware-example
export QEMU_TIMEOUT=${QEMU_TIMEOUT:-60}
# The checks expect the default 4,096-cell grid (the Info bytes of the hello check).
unset MOUTHPOSE_FW_GRID_CELLS

missing=0
need() { # need TOOL HOW
    if ! command -v "$1" >/dev/null 2>&1; then
        echo "qemu-selftest: $1 not found; install it with: $2" >&2
        missing=1
    fi
}
need cargo "rustup (https://rustup.rs)"
need qemu-system-arm "apt-get update && apt-get install -y qemu-system-arm"
need timeout "apt-get install -y coreutils"
need stdbuf "apt-get install -y coreutils"
if ! command -v defmt-print >/dev/null 2>&1 && [ ! -x "${CARGO_HOME:-$HOME/.cargo}/bin/defmt-print" ]; then
    echo "qemu-selftest: defmt-print not found; install it with: cargo install defmt-print --locked" >&2
    missing=1
fi
if command -v rustup >/dev/null 2>&1 && ! rustup target list --installed | grep -qx "$TARGET"; then
    echo "qemu-selftest: Rust target $TARGET missing; install it with: rustup target add $TARGET" >&2
    missing=1
fi
[ "$missing" -eq 0 ] || exit 127

echo "==> qemu-selftest: cargo build --release --locked"
cargo build --release --locked

log_dir=$(mktemp -d)
trap 'rm -rf "$log_dir"' EXIT
passed=0
failed=0
pass() { echo "ok   $1"; passed=$((passed + 1)); }
fail() { echo "FAIL $1: $2"; failed=$((failed + 1)); }

# run NAME [ARGS...]: boots the ELF, log in $log_dir/NAME.log, sets $status.
run() {
    local name=$1
    shift
    set +e
    ./qemu-run.sh "$ELF" "$@" >"$log_dir/$name.log" 2>&1
    status=$?
    set -e
}
show() { sed 's/^/    | /' "$log_dir/$1.log" | tail -n "${2:-15}"; }

check_selftest() {
    run selftest selftest
    if [ "$status" -eq 0 ] && grep -q "selftest: PASS" "$log_dir/selftest.log"; then
        pass "selftest: $(grep -o 'selftest: PASS.*' "$log_dir/selftest.log")"
        grep -o 'stack: .*' "$log_dir/selftest.log" | sed 's/^/     /'
    else
        fail selftest "exit status $status, no 'selftest: PASS' line"
        show selftest
    fi
}

check_bench() {
    local a b
    run bench1 bench 3
    local s1=$status
    run bench2 bench 3
    local s2=$status
    # The SysTick-derived count covers every frame; TIM2's exact count only frames without a
    # SysTick wrap (0 when every frame is longer than one 24-bit SysTick period).
    a=$(grep -o '[0-9]* instructions/frame (SysTick' "$log_dir/bench1.log" | cut -d' ' -f1 || true)
    b=$(grep -o '[0-9]* instructions/frame (SysTick' "$log_dir/bench2.log" | cut -d' ' -f1 || true)
    if [ "$s1" -eq 0 ] && [ "$s2" -eq 0 ] && [ -n "$a" ] && [ "$a" -gt 0 ] && [ "$a" = "$b" ]; then
        pass "bench: $a instructions per 3,000-point frame, twice"
    else
        fail bench "exit statuses $s1/$s2, instructions/frame '$a' vs '$b'"
        show bench1
    fi
}

check_fault() {
    run fault fault
    if [ "$status" -eq 1 ] && grep -q "HardFault: pc=" "$log_dir/fault.log" &&
        grep -q "bfar=0x1ffffff0" "$log_dir/fault.log"; then
        pass "fault: HardFault handler logged the frame and exited 1"
    else
        fail fault "exit status $status (1 expected), HardFault lines missing"
        show fault
    fi
}

check_panic() {
    run panic panic
    if [ "$status" -eq 1 ] && grep -q "panic: panicked at" "$log_dir/panic.log"; then
        pass "panic: logged and exited 1"
    else
        fail panic "exit status $status (1 expected), no panic line"
        show panic
    fi
}

# QEMU drops what the firmware sends while no one holds the pty open and notices an opened
# pty about a second later, so the host opens it, waits, and then speaks first (and says Hello
# again if the first one got no answer). Hello -> Info rather than Ping -> Pong: a Pong frame is
# the same bytes as its Ping, so an echo would pass a Ping check.
HELLO='\x01\x06\x02\xd3\x73\xd7\xaf\x00'
INFO_HEX="01 02 02 02 01 16 09 73 74 6d 33 32 66 34 30 35 80 20 80 08 40 c0 07 52 81 38 1d 00"
check_hello() {
    local pty_file=$log_dir/pty got="" pid i attempt want_len
    want_len=$(echo "$INFO_HEX" | wc -w)
    set -m # the runner gets its own process group, so that all of it can be stopped
    QEMU_TIMEOUT=30 QEMU_PTY_FILE=$pty_file ./qemu-run.sh "$ELF" serve >"$log_dir/hello.log" 2>&1 &
    pid=$!
    set +m
    for i in $(seq 150); do
        [ -s "$pty_file" ] && grep -q "serve: USART1" "$log_dir/hello.log" && break
        sleep 0.1
    done
    if [ -s "$pty_file" ]; then
        local pty
        pty=$(cat "$pty_file")
        exec 3<>"$pty"
        stty -F "$pty" raw -echo 2>/dev/null || true
        sleep 1.5
        for attempt in 1 2 3; do
            printf "$HELLO" >&3
            got=$(timeout 3 head -c "$want_len" <&3 | od -An -v -tx1 | tr -s ' \n' ' ' | sed 's/^ //; s/ $//' || true)
            [ -n "$got" ] && break
        done
        exec 3>&-
    fi
    kill -TERM -- "-$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
    if [ "$got" = "$INFO_HEX" ]; then
        pass "hello: Hello -> Info ($want_len bytes) through USART1 and the pty"
    else
        fail hello "sent Hello, expected Info '$INFO_HEX', got '$got'"
        show hello
    fi
}

case "${1:-all}" in
    selftest) check_selftest ;;
    hello) check_hello ;;
    all)
        check_selftest
        check_bench
        check_fault
        check_panic
        check_hello
        ;;
    *) echo "usage: $0 [all|selftest|hello]" >&2; exit 2 ;;
esac

echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ]
