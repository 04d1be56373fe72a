"""Replays the robust mode's last step, the turn by the skin ring's curved slope
(`kernel::robust::skin_check::curved`), with other gains, on the traced cues that
`scripts/diag/candidates.py` dumps: what a gain would give without rebuilding the kernel.

Usage:
  cargo build --release -p mouthpose --features trace --target-dir target/trace
  PERT=all DUMP=/tmp/dev.ndjson python3 scripts/diag/candidates.py dev2 fresh ...
  python3 scripts/diag/curve_gains.py /tmp/dev.ndjson [/tmp/test.ndjson]   # the kernel's gains
  python3 scripts/diag/curve_gains.py --state open --occluded 0 \\
      --kx 0.35,0.5,0.7 --ky 0.25,0.35,0.45 /tmp/dev.ndjson /tmp/test.ndjson   # a grid

The trace build prints, before the turn, the normal after the skin check and blend
(`checked`), the slope's deviation from the state's mean slope `(b, c - c0)` (`curve_slope`)
and the pose frame's x and y (`frame_x`, `frame_y`). The replay does what `curved` does: no
turn where the estimate is flagged `background`, where no slope was traced, or where a
deviation exceeds 0.35; otherwise the normal `z - kx b x - ky (c - c0) y`, normalised, with
the gains of the estimate's state, in the clear or behind an occluder (flag `occluder`).
With the kernel's own gains (`KERNEL` below, which must be kept equal to `prior` in
`skin_check.rs`) it prints how far the replay lies from the traced final normal: 0.0000°
when the two agree. Failed estimates count 180°, as `mouthpose eval` counts them.
"""
import argparse, copy, json, math

import numpy as np

# (state) -> ((kx, ky) in the clear, (kx, ky) behind an occluder): `skin_check::prior`.
KERNEL = {
    'closed': ((0.3, 0.25), (0.3, 0.35)),
    'half_open': ((0.5, 0.35), (0.35, 0.35)),
    'open': ((0.5, 0.35), (0.35, 0.35)),
}
MAX_CURVE_SLOPE = 0.35
CONDS = ('clean', 'poor', 'spoon')
STATES = ('closed', 'half_open', 'open')


def replay(r, gains):
    c = r['cues']
    n = np.array(c.get('checked', c['final']), dtype=float)
    if 'background' in r['flags'] or 'curve_slope' not in c:
        return n
    b, up, _ = c['curve_slope']
    if not (abs(b) <= MAX_CURVE_SLOPE and abs(up) <= MAX_CURVE_SLOPE):
        return n
    kx, ky = gains[r['state']][1 if 'occluder' in r['flags'] else 0]
    if kx == 0 and ky == 0:
        return n
    t = n - kx * b * np.array(c['frame_x']) - ky * up * np.array(c['frame_y'])
    return t / np.linalg.norm(t)


def angle(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return math.degrees(math.acos(min(1.0, abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b))))


def cells(rows, gains):
    out = {}
    for r in rows:
        e = angle(replay(r, gains), r['truth']) if r['ok'] else 180.0
        out.setdefault((r['cond'], r['state']), []).append(e)
    return out


def mean(out, cond, state):
    v = out.get((cond, state))
    return float('nan') if not v else float(np.mean(v))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('dumps', nargs='+', help='candidates.py DUMP files (one table each)')
    ap.add_argument('--state', choices=STATES, help='scan this state\'s gains')
    ap.add_argument('--occluded', type=int, choices=(0, 1), default=0,
                    help='scan the gains behind an occluder (1) or in the clear (0)')
    ap.add_argument('--kx', default='', help='comma list of gains along the corner axis')
    ap.add_argument('--ky', default='', help='comma list of gains across it')
    a = ap.parse_args()
    files = [(f, [json.loads(l) for l in open(f)]) for f in a.dumps]
    for f, rows in files:
        if not any('checked' in r['cues'] for r in rows):
            raise SystemExit(f'{f}: no `checked` cue: dump it with the trace build of this tree')
        worst = max((angle(replay(r, KERNEL), r['cues']['final']) for r in rows if r['ok']), default=0.0)
        out = cells(rows, KERNEL)
        print(f'{f}: {len(rows)} scenes, replay vs traced final at most {worst:.4f} deg')
        print('  kernel gains  ' + ' | '.join(
            c + ' ' + ' / '.join('%.3f' % mean(out, c, s) for s in STATES) for c in CONDS))
    if not a.state:
        return
    kxs = [float(x) for x in a.kx.split(',') if x] or [KERNEL[a.state][a.occluded][0]]
    kys = [float(x) for x in a.ky.split(',') if x] or [KERNEL[a.state][a.occluded][1]]
    where = 'behind an occluder' if a.occluded else 'in the clear'
    print(f'{a.state} {where}: mean degrees clean / poor segmentation / spoon, per file')
    for kx in kxs:
        for ky in kys:
            g = copy.deepcopy(KERNEL)
            pair = list(g[a.state])
            pair[a.occluded] = (kx, ky)
            g[a.state] = tuple(pair)
            line = []
            for _, rows in files:
                out = cells([r for r in rows if r['state'] == a.state], g)
                line.append(' / '.join('%.3f' % mean(out, c, a.state) for c in CONDS))
            print(f'  kx {kx:.2f} ky {ky:.2f}  ' + ' | '.join(line))


if __name__ == '__main__':
    main()
