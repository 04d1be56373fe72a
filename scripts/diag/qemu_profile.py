#!/usr/bin/env python3
"""Per-function instruction profile of the firmware under QEMU, from an execution trace.

QEMU has no cycle counter and no plugin headers here, but `-d in_asm,exec,nochain` prints each
translation block once when it is translated (`IN:` and its instructions) and a `Trace` line
each time it runs. Instructions executed = sum over blocks of runs x block length; each block is
attributed to the ELF symbol that contains its first address (LTO inlines most of the kernel,
so a symbol includes what was inlined into it).

    scripts/diag/qemu_profile.py ELF [MODE ARGS...]        # default: bench 1
    PROFILE_LINES=analyse scripts/diag/qemu_profile.py ELF  # also: source lines of symbols
                                                            # matching "analyse"

runs QEMU (netduinoplus2, -icount shift=0) with the firmware's semihosting command line, streams
the trace through a pipe (a bench frame is ~2 GB of text: nothing is written to disk) and prints
the top functions. Needs qemu-system-arm and llvm-nm. The firmware's self-test runs first in
every mode, so `bench 1` profiles the self-test frame plus one bench frame (the same scene).
"""
import bisect
import collections
import os
import re
import subprocess
import sys
import tempfile


def symbols(elf):
    out = subprocess.run(["llvm-nm", "-n", "-C", "--defined-only", elf],
                         capture_output=True, text=True, check=True).stdout
    addrs, names = [], []
    for line in out.splitlines():
        parts = line.split(" ", 2)
        if len(parts) == 3 and parts[1].lower() == "t":
            addrs.append(int(parts[0], 16) & ~1)
            names.append(parts[2])
    return addrs, names


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    elf = sys.argv[1]
    mode = sys.argv[2:] or ["bench", "1"]
    addrs, names = symbols(elf)
    semi = ",".join(["enable=on", "target=native", "arg=fw"] + [f"arg={a}" for a in mode])
    with tempfile.TemporaryDirectory() as tmp:
        fifo = os.path.join(tmp, "trace")
        os.mkfifo(fifo)
        qemu = subprocess.Popen(
            ["timeout", "1800", "qemu-system-arm", "-machine", "netduinoplus2", "-nographic",
             "-monitor", "none", "-icount", "shift=0", "-semihosting-config", semi,
             "-serial", "null", "-kernel", elf, "-d", "in_asm,exec,nochain", "-D", fifo],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        block_len = {}
        runs = collections.Counter()
        insn = re.compile(r"^0x([0-9a-f]{8}):")
        trace = re.compile(r"^Trace \d+: \S+ \[[0-9a-f]+/([0-9a-f]+)/")
        current = None
        with open(fifo, errors="replace") as f:
            for line in f:
                if line.startswith("Trace"):
                    m = trace.match(line)
                    if m:
                        runs[int(m.group(1), 16)] += 1
                    current = None
                elif line.startswith("IN:"):
                    current = "new"
                elif current is not None:
                    m = insn.match(line)
                    if m:
                        pc = int(m.group(1), 16)
                        if current == "new":
                            current = pc
                            block_len[pc] = 0
                        block_len[current] += 1
                    elif not line.strip():
                        current = None
        qemu.wait()
    per_fn = collections.Counter()
    for pc, n in runs.items():
        i = bisect.bisect_right(addrs, pc) - 1
        name = names[i] if i >= 0 else f"0x{pc:08x}"
        per_fn[name] += n * block_len.get(pc, 0)
    total = sum(per_fn.values())
    print(f"{total:,} instructions ({' '.join(mode)}, self-test included)")
    for name, n in per_fn.most_common(40):
        print(f"{n:>12,} {100.0 * n / total:5.1f} %  {re.sub(r'::h[0-9a-f]{16}$', '', name)[:110]}")
    pattern = os.environ.get("PROFILE_LINES")
    if pattern:
        lines_of(elf, addrs, names, runs, block_len, pattern, total)


def lines_of(elf, addrs, names, runs, block_len, pattern, total):
    """Cost of the blocks inside symbols matching `pattern`, by source line (innermost inlined
    frame, with the outermost kernel frame it was inlined into)."""
    pcs = []
    for pc, n in runs.items():
        i = bisect.bisect_right(addrs, pc) - 1
        if i >= 0 and pattern in names[i]:
            pcs.append((pc, n * block_len.get(pc, 0)))
    if not pcs:
        return
    query = "\n".join(f"0x{pc:x}" for pc, _ in pcs) + "\n"
    out = subprocess.run(["llvm-addr2line", "-e", elf, "-f", "-i", "-C", "-a"], input=query,
                         capture_output=True, text=True, check=True).stdout
    chains, cur = {}, None
    lines = out.splitlines()
    k = 0
    while k < len(lines):
        if lines[k].startswith("0x"):
            cur = int(lines[k], 16)
            chains[cur] = []
            k += 1
            continue
        fn, loc = lines[k], lines[k + 1] if k + 1 < len(lines) else "?"
        chains[cur].append((fn, re.sub(r".*/(src/)", r"\1", loc)))
        k += 2
    by_line = collections.Counter()
    for pc, cost in pcs:
        chain = chains.get(pc) or [("?", "?")]
        inner = chain[0][1]
        outer = next((loc for fn, loc in reversed(chain) if "mouthpose_kernel" in fn), chain[-1][1])
        by_line[f"{inner}  (in {outer})" if outer != inner else inner] += cost
    print(f"\nsource lines in symbols matching {pattern!r}:")
    for line, n in by_line.most_common(int(os.environ.get("PROFILE_TOP", "30"))):
        print(f"{n:>12,} {100.0 * n / total:5.1f} %  {line[:140]}")


if __name__ == "__main__":
    main()
