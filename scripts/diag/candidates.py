"""Each cue's normal against the truth: the robust mode's inner contour, outer lip border, lips
(what the lips give before the skin check), skin ring plane (as fitted, before the skin check
turns it up by its face prior), and the final posture.

Usage:
  cargo build --release -p mouthpose --features trace --target-dir target/trace
  python3 scripts/diag/candidates.py SCENES_DIR...                # a table per state
  PERT=clean python3 scripts/diag/candidates.py DIR...             # clean | poor | spoon | all
  DUMP=cues.ndjson python3 scripts/diag/candidates.py DIR...       # also one JSON line per scene
  VOXEL=2 python3 scripts/diag/candidates.py DIR...                # another voxel edge, mm (1)

Runs `fit --json --voxel 1 --state <true state>` (or `--voxel $VOXEL`) of the trace build (MOUTHPOSE_TRACE, default
target/trace/release/mouthpose) scene by scene, reads its `TRACE <cue> x y z` lines, and
expresses every cue's normal in the head frame of truth.json (`head_ypr_deg`), as
`scripts/diag/normal_bias.py` does: `ex` is the error about the head's vertical axis, `ey`
about its horizontal one, degrees (+ey: the cue faces too far down). For each cue: the mean
angle from the truth; the offsets and slopes of a linear fit of `ex` and `ey` against the head's
yaw, pitch and roll (a positive `ex`-yaw or a negative `ey`-pitch slope: the cue turns less than
the head); and the scatter left after that fit (1.4826 x the median absolute deviation).
docs/DEVELOPING.md, "What the ninth session learned", has the figures.
"""
import json, math, os, subprocess, sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np

BIN = os.environ.get('MOUTHPOSE_TRACE', 'target/trace/release/mouthpose')
CUES = ('final', 'lips', 'skin', 'skin_up', 'inner', 'outer')


def state_of(scene):
    t = json.load(open(os.path.join(scene, 'truth.json')))
    return t


def run(scene):
    t = state_of(scene)
    p = subprocess.run(
        [BIN, 'fit', '--json', '--voxel', os.environ.get('VOXEL', '1'), '--state', t['state'].replace('_', '-'), scene],
        capture_output=True, text=True)
    cues = {}
    for line in p.stderr.splitlines():
        if line.startswith('TRACE '):
            _, k, x, y, z = line.split()
            cues[k] = [float(x), float(y), float(z)]
    if not p.stdout.strip():
        sys.exit(f'{BIN} gave no output for {scene}: {p.stderr.strip()}')
    j = json.loads(p.stdout.splitlines()[0])
    if j.get('ok') and not cues:
        sys.exit(f'{BIN} printed no TRACE lines: is it built with --features trace?')
    cues['final'] = j.get('normal')
    pert = t['perturbations']
    cond = 'clean' if not pert else ('spoon' if 'spoon' in pert else 'poor')
    return dict(scene=scene, state=t['state'], cond=cond, ok=j.get('ok'), truth=t['normal'],
                ypr=t['head_ypr_deg'], cues=cues, flags=j.get('quality', {}).get('flags', []))


def head(ypr):
    y, p, r = map(math.radians, ypr)
    ry = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    rz = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    return ry @ rx @ rz


def errors(n, ypr):
    h = head(ypr).T @ np.asarray(n)
    return math.degrees(math.atan2(h[0], -h[2])), math.degrees(math.atan2(h[1], -h[2]))


def angle(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return math.degrees(math.acos(min(1.0, abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b))))


def mad(v):
    return 1.4826 * np.median(np.abs(v - np.median(v)))


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    if not os.path.exists(BIN):
        sys.exit(f'{BIN} not found: cargo build --release -p mouthpose --features trace '
                 '--target-dir target/trace (or set MOUTHPOSE_TRACE)')
    scenes = [os.path.join(d, s) for d in sys.argv[1:] for s in sorted(os.listdir(d))
              if os.path.isfile(os.path.join(d, s, 'truth.json'))]
    with ThreadPoolExecutor(os.cpu_count() or 2) as pool:
        rows = list(pool.map(run, scenes))
    if os.environ.get('DUMP'):
        with open(os.environ['DUMP'], 'w') as f:
            for r in rows:
                f.write(json.dumps(r) + '\n')
    want = os.environ.get('PERT', 'clean')
    for st in ('closed', 'half_open', 'open'):
        sel = [r for r in rows if r['state'] == st and r['ok'] and want in ('all', r['cond'])]
        if not sel:
            continue
        print(f'== {st} ({want}, {len(sel)} estimates)')
        print('  cue     n   mean° | ex: off°  yaw%  scatter° | ey: off°  pitch%  yaw%  scatter°')
        for cue in CUES:
            pts = [(r['ypr'], r['truth'], r['cues'][cue]) for r in sel if r['cues'].get(cue)]
            if len(pts) < 5:
                continue
            e = np.array([errors(n, ypr) for ypr, _, n in pts])
            a = np.array([[1.0, *ypr] for ypr, _, _ in pts])
            cx, *_ = np.linalg.lstsq(a, e[:, 0], rcond=None)
            cy, *_ = np.linalg.lstsq(a, e[:, 1], rcond=None)
            mean = np.mean([angle(n, t) for _, t, n in pts])
            print(f'  {cue:6s} {len(pts):3d} {mean:6.2f} | {cx[0]:+6.2f} {100 * cx[1]:+5.1f} '
                  f'{mad(e[:, 0] - a @ cx):6.2f}    | {cy[0]:+6.2f} {100 * cy[2]:+6.1f} '
                  f'{100 * cy[1]:+5.1f} {mad(e[:, 1] - a @ cy):6.2f}')


main()
