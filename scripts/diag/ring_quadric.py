"""The skin ring's tangent at the mouth centre from a quadric with a separate vertical curvature
above and below the centre, and what correcting the posture by it would gain: the prototype,
on the host's exported ring, of what the kernel now does with the cubic model
(`kernel::skin_curve`, `robust::skin_check::curved`; docs/DEVELOPING.md, "What the fifteenth
session learned"). Run on a build with that turn, it measures what a further turn would add.

Usage:
  cargo build --release -p mouthpose
  python3 scripts/diag/ring_quadric.py --train DIR... --test DIR...
  CAP=128 python3 scripts/diag/ring_quadric.py ...      # keep at most CAP ring points (stride)
  MODEL=cubic python3 scripts/diag/ring_quadric.py ...  # v^2 + v^3 instead of the split v^2
  MODEL=cubic MOMENTS=1 python3 ...                     # ... from f32 moments, as a kernel would

For every scene directory (with a truth.json) it runs `fit --json --state <true state>
--export-ply` of MOUTHPOSE_BIN (default target/release/mouthpose), takes the skin ring (the
PLY's cyan points: what the kernel was given) and the estimate's frame (its transform: x axis
along the mouth, z the posture normal, origin the centre), and fits to the ring points within
29 mm of the centre's depth, in that frame,

    w = a + b u + c v + d u^2 + e u v + f_up v^2 [v < 0] + f_low v^2 [v > 0]

(u along the mouth, v down the face, w along the normal; mm), or with MODEL=cubic
`... + f v^2 + g v^3`, a polynomial: its normal equations follow from the ring's moments of
degree <= 6 in camera coordinates (84 sums), so a kernel need not store the ring. MOMENTS=1
takes them so, in f32 (sums about the mouth points' mean, scaled by 32 mm; the conversion to
the estimate's frame and a Cholesky solve in f32 too) and prints how far that slope lies from
the direct fit's. (b, c) is the ring surface's
slope at the centre. The corrected normal is `z - kx (b - b0) x - ky (c - c0) y`, normalised,
with the gains GAINS per state below and the offsets (b0, c0) the medians over the clean
scenes of the --train sets (the lean the prior leaves). Not applied where the estimate is
flagged `background` (a leaking mask's ring follows the strip), nor to closed mouths unless
flagged `occluder`. Prints, per state and condition, the mean angle from the truth now and
corrected, for the train and the test sets.
"""
import json, math, os, subprocess, sys, tempfile
from concurrent.futures import ThreadPoolExecutor

import numpy as np

BIN = os.environ.get('MOUTHPOSE_BIN', 'target/release/mouthpose')
CAP = int(os.environ.get('CAP', '0'))
# (kx, ky): the share of the slope's deviation taken, across and up-down.
GAINS = {'closed': (0.0, 0.25), 'half_open': (0.25, 0.25), 'open': (0.25, 0.25)}
DEPTH_GATE_MM = 29.0
CYAN = (40, 200, 220)
RED = (220, 40, 40)


def read_ply(path):
    b = open(path, 'rb').read()
    end = b.index(b'end_header\n') + len(b'end_header\n')
    header = b[:end].decode().split('\n')
    n = int(next(l for l in header if l.startswith('element vertex')).split()[2])
    dt = np.dtype([('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('r', 'u1'), ('g', 'u1'), ('b', 'u1')])
    return np.frombuffer(b[end:end + n * dt.itemsize], dtype=dt)


def run(scene, tmp):
    t = json.load(open(os.path.join(scene, 'truth.json')))
    ply = os.path.join(tmp, scene.strip('/').replace('/', '_') + '.ply')
    p = subprocess.run([BIN, 'fit', '--json', '--state', t['state'].replace('_', '-'),
                        '--export-ply', ply, scene], capture_output=True, text=True)
    j = json.loads(p.stdout.splitlines()[0])
    if not j.get('ok'):
        return None
    a = read_ply(ply)
    cyan = (a['r'] == CYAN[0]) & (a['g'] == CYAN[1]) & (a['b'] == CYAN[2])
    ring = np.stack([a['x'][cyan], a['y'][cyan], a['z'][cyan]], 1).astype(float)
    red = (a['r'] == RED[0]) & (a['g'] == RED[1]) & (a['b'] == RED[2])
    cloud = np.stack([a['x'][red], a['y'][red], a['z'][red]], 1).astype(float)
    # The moments' origin: the mouth points' mean, without a leak's background (the kernel
    # places its ring origin alike, mouthpose_kernel::skin::BACKGROUND_BEHIND_MM).
    origin = cloud[np.abs(cloud[:, 2] - np.median(cloud[:, 2])) < 100.0].mean(0)
    pert = t['perturbations']
    cond = 'clean' if not pert else ('spoon' if 'spoon' in pert else 'poor')
    return dict(state=t['state'], cond=cond, truth=np.array(t['normal']),
                T=np.array(j['transform']), ring=ring, origin=origin, flags=j['quality']['flags'])


MODEL = os.environ.get('MODEL', 'split')
MOMENTS = os.environ.get('MOMENTS') == '1'
SCALE_MM = 32.0
EXPONENTS = [(a, b, d - a - b) for d in range(7) for a in range(d + 1) for b in range(d + 1 - a)]
INDEX = {e: i for i, e in enumerate(EXPONENTS)}


def moments_f32(d):
    """Sums of x^a y^b z^c over the scaled points `d`, a + b + c <= 6, accumulated in f32."""
    m = np.zeros(len(EXPONENTS), np.float32)
    ex = np.array(EXPONENTS)
    for p in d.astype(np.float32):
        m += p[0] ** ex[:, 0] * p[1] ** ex[:, 1] * p[2] ** ex[:, 2]
    return m


def moment_of(forms, m):
    """Sum over the points of a product of linear forms `(lx, ly, lz, l0)`, from the moments."""
    poly = {(0, 0, 0): np.float32(1)}
    for f in forms:
        out = {}
        for (a, b, c), k in poly.items():
            for (da, db, dc), l in (((1, 0, 0), f[0]), ((0, 1, 0), f[1]), ((0, 0, 1), f[2]),
                                    ((0, 0, 0), f[3])):
                e = (a + da, b + db, c + dc)
                out[e] = np.float32(out.get(e, np.float32(0)) + k * np.float32(l))
        poly = out
    return np.float32(sum(np.float32(k) * m[INDEX[e]] for e, k in poly.items()))


def cholesky_solve_f32(g, h):
    n = len(h)
    low = np.zeros((n, n), np.float32)
    for i in range(n):
        for j in range(i + 1):
            s = np.float32(g[i, j] - low[i, :j] @ low[j, :j])
            if i == j:
                if s <= 0:
                    return None
                low[i, i] = np.sqrt(s)
            else:
                low[i, j] = s / low[j, j]
    y = np.zeros(n, np.float32)
    for i in range(n):
        y[i] = (h[i] - low[i, :i] @ y[:i]) / low[i, i]
    x = np.zeros(n, np.float32)
    for i in reversed(range(n)):
        x[i] = (y[i] - low[i + 1:, i] @ x[i + 1:]) / low[i, i]
    return x


def slope_from_moments(p, origin, frame, centre):
    """The cubic model's (b, c) from the f32 moments of the points `p` about `origin`."""
    m = moments_f32((p - origin) / SCALE_MM)
    f = frame.astype(np.float32)
    t = ((origin - centre) / SCALE_MM).astype(np.float32)
    u, v, w = ((*f[:, k], f[:, k] @ t) for k in range(3))
    phi = [[], [u], [v], [u, u], [u, v], [v, v], [v, v, v]]
    g = np.array([[moment_of(a + b, m) for b in phi] for a in phi], np.float32)
    h = np.array([moment_of(a + [w], m) for a in phi], np.float32)
    x = cholesky_solve_f32(g, h)
    return None if x is None else (float(x[1]), float(x[2]))


def slope(r):
    """(b, c) of the ring's quadric in the estimate's frame, or None."""
    frame, centre = r['T'][:3, :3], r['T'][:3, 3]
    p = r['ring']
    if CAP:
        k = 1
        while len(p[::k]) > CAP:
            k *= 2
        p = p[::k]
    p = p[np.abs(p[:, 2] - centre[2]) < DEPTH_GATE_MM] - centre
    if len(p) < 30:
        return None
    u, v, w = p @ frame[:, 0], p @ frame[:, 1], p @ frame[:, 2]
    if MODEL == 'cubic':
        a = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v, v * v * v], 1)
    else:
        a = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v * (v < 0), v * v * (v > 0)], 1)
    if np.linalg.cond(a) > 1e6:
        return None
    co = np.linalg.lstsq(a, w, rcond=None)[0]
    if MOMENTS and MODEL == 'cubic':
        q = slope_from_moments(p + centre, r['origin'], frame, centre)
        r['moment_gap_deg'] = 999.0 if q is None else math.degrees(
            max(abs(q[0] - co[1]), abs(q[1] - co[2])))
    return co[1], co[2]


def corrected(r, off):
    frame = r['T'][:3, :3]
    kx, ky = GAINS[r['state']]
    skip = 'background' in r['flags'] or (r['state'] == 'closed' and 'occluder' not in r['flags'])
    if r['slope'] is None or skip:
        return frame[:, 2]
    b, c = r['slope']
    n = frame[:, 2] - kx * (b - off[0]) * frame[:, 0] - ky * (c - off[1]) * frame[:, 1]
    return n / np.linalg.norm(n)


def angle(a, b):
    return math.degrees(math.acos(min(1.0, abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b))))


def scenes(dirs):
    return [os.path.join(d, s) for d in dirs for s in sorted(os.listdir(d))
            if os.path.isfile(os.path.join(d, s, 'truth.json'))]


def main():
    args = sys.argv[1:]
    if '--train' not in args or '--test' not in args:
        sys.exit(__doc__)
    i, j = args.index('--train'), args.index('--test')
    train = args[i + 1:j] if i < j else args[i + 1:]
    test = args[j + 1:] if j > i else args[j + 1:i]
    if not os.path.exists(BIN):
        sys.exit(f'{BIN} not found: cargo build --release -p mouthpose (or set MOUTHPOSE_BIN)')
    groups = {}
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(os.cpu_count() or 2) as pool:
        for name, dirs in (('train', train), ('test', test)):
            rows = [r for r in pool.map(lambda s: run(s, tmp), scenes(dirs)) if r]
            for r in rows:
                r['slope'] = slope(r)
            groups[name] = rows
    print(f'{"state":9s} {"condition":9s} | train: n now -> corrected | test: n now -> corrected')
    for st in ('closed', 'half_open', 'open'):
        clean = [r['slope'] for r in groups['train'] if r['state'] == st and r['cond'] == 'clean'
                 and r['slope'] is not None]
        off = np.median(np.array(clean), axis=0) if clean else (0.0, 0.0)
        for cond in ('clean', 'poor', 'spoon'):
            cells = []
            for name in ('train', 'test'):
                sel = [r for r in groups[name] if r['state'] == st and r['cond'] == cond]
                if not sel:
                    cells.append('   -')
                    continue
                now = np.mean([angle(r['T'][:3, 2], r['truth']) for r in sel])
                new = np.mean([angle(corrected(r, off), r['truth']) for r in sel])
                cells.append(f'{len(sel):4d} {now:.3f} -> {new:.3f}')
            print(f'{st:9s} {cond:9s} | ' + ' | '.join(cells)
                  + f'   (offsets b0 {off[0]:+.4f}, c0 {off[1]:+.4f})')
    for leak in (False, True):
        gaps = [r['moment_gap_deg'] for g in groups.values() for r in g
                if 'moment_gap_deg' in r and ('background' in r['flags']) == leak]
        if gaps:
            ok = [g for g in gaps if g < 999.0]
            print(f'f32 moments against the direct fit, {"flagged" if leak else "not flagged"} '
                  f'background: {len(gaps)} slopes, median {np.median(ok):.5f}°, largest '
                  f'{max(ok):.4f}°; {len(gaps) - len(ok)} not positive definite in f32')


main()
