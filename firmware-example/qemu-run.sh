#!/usr/bin/env bash
# Cargo runner: boots an ELF on QEMU's netduinoplus2 (STM32F405) and decodes its defmt log.
#
#   ./qemu-run.sh ELF [MODE ARGS...]        (cargo run --release -- [MODE ARGS...])
#
# MODE ARGS become the firmware's semihosting command line: selftest (default), bench [N],
# serve, fault, panic. Exit status: the firmware's (0 pass, 1 fail), 124 on timeout, 127 when a
# tool is missing.
#
# Environment:
#   QEMU_TIMEOUT   seconds before QEMU is killed (default 60; 600 for serve)
#   QEMU_SERIAL    QEMU -serial backend for USART1 (default null; pty for serve)
#   QEMU_PTY_FILE  with QEMU_SERIAL=pty: write the pty's path to this file once it is known
#   QEMU_ICOUNT    -icount value (default shift=0: 1 instruction = 1 ns of virtual time)
#   DEFMT_PRINT    the defmt-print binary (default: defmt-print on PATH or in ~/.cargo/bin)
#
# Semihosting output (the defmt stream) and QEMU's own messages share QEMU's stdout. QEMU prints
# "char device redirected to /dev/pts/N" there for a pty before the guest runs; stdbuf -oL
# makes that line arrive first, and it is split off before defmt-print sees the stream.
set -euo pipefail

die_missing() {
    echo "qemu-run.sh: $1 not found. Install it with:" >&2
    echo "    $2" >&2
    exit 127
}

if [ $# -lt 1 ]; then
    echo "usage: $0 ELF [selftest | bench [N] | serve | fault | panic]" >&2
    exit 2
fi
elf=$1
shift

command -v qemu-system-arm >/dev/null 2>&1 ||
    die_missing qemu-system-arm "apt-get update && apt-get install -y qemu-system-arm"
defmt_print=${DEFMT_PRINT:-}
if [ -z "$defmt_print" ]; then
    if command -v defmt-print >/dev/null 2>&1; then
        defmt_print=defmt-print
    elif [ -x "${CARGO_HOME:-$HOME/.cargo}/bin/defmt-print" ]; then
        defmt_print="${CARGO_HOME:-$HOME/.cargo}/bin/defmt-print"
    else
        die_missing defmt-print "cargo install defmt-print --locked"
    fi
fi
command -v stdbuf >/dev/null 2>&1 || die_missing stdbuf "apt-get install -y coreutils"
command -v timeout >/dev/null 2>&1 || die_missing timeout "apt-get install -y coreutils"

mode=${1:-selftest}
if [ "$mode" = serve ]; then
    serial=${QEMU_SERIAL:-pty}
    limit=${QEMU_TIMEOUT:-600}
else
    serial=${QEMU_SERIAL:-null}
    limit=${QEMU_TIMEOUT:-60}
fi

# The command line the firmware reads: program name first, as in C's argv.
semi="enable=on,target=native,arg=$(basename "$elf")"
for a in "$@"; do
    case $a in
        *,*) echo "qemu-run.sh: firmware arguments cannot contain commas: $a" >&2; exit 2 ;;
    esac
    semi="$semi,arg=$a"
done

# The pty line (if any) goes to stderr and QEMU_PTY_FILE; the rest is the defmt stream.
split_pty_line() {
    if [ "$serial" = pty ]; then
        local line
        IFS= read -r line || true
        echo "qemu-run.sh: $line" >&2
        if [ -n "${QEMU_PTY_FILE:-}" ]; then
            local pty=${line#*redirected to }
            pty=${pty%% *}
            printf '%s\n' "$pty" >"$QEMU_PTY_FILE"
        fi
    fi
    exec "$defmt_print" -e "$elf"
}

set +e
stdbuf -oL timeout --foreground -k 5 "$limit" \
    qemu-system-arm \
    -machine netduinoplus2 \
    -nographic \
    -monitor none \
    -icount "${QEMU_ICOUNT:-shift=0}" \
    -semihosting-config "$semi" \
    -serial "$serial" \
    -kernel "$elf" |
    split_pty_line
status=("${PIPESTATUS[@]}")
set -e
qemu_status=${status[0]}
if [ "$qemu_status" -eq 124 ]; then
    echo "qemu-run.sh: QEMU timed out after ${limit}s (QEMU_TIMEOUT)" >&2
elif [ "$qemu_status" -ne 0 ]; then
    echo "qemu-run.sh: firmware exited with status $qemu_status" >&2
fi
if [ "${status[1]}" -ne 0 ] && [ "$qemu_status" -eq 0 ]; then
    echo "qemu-run.sh: defmt-print failed (status ${status[1]})" >&2
    exit "${status[1]}"
fi
exit "$qemu_status"
