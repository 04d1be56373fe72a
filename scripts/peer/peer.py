"""The peer: FP-MODs on the paper's own stack, as a Python researcher writes it.

numpy deprojection of the masked depth (Eq. 1), Open3D ``voxel_down_sample``, numpy least
squares for the plane, quadric, ellipse and circle (``../shared/METHOD.md``), the posture as
Euler ZYX angles and ``T_mp`` (Eq. 11). One BLAS thread (OMP/OpenBLAS/MKL_NUM_THREADS=1, set
below before numpy loads). Only the compute is timed: the frames are read once, outside the
timing loop, exactly like ``host-bridge/benches/compare.rs`` times ours.

usage: peer.py SCENES_DIR --out FILE [--voxels 0,1,2,3] [--sizes ...] [--budget-ms 400]
               [--min-runs 7] [--quick] [--breakdown]

Algorithm, per frame (the mouth state is given, as the paper's segmenter gives it):
  closed     quadric z = c0 + c1 x + c2 y + c3 x^2 + c4 xy + c5 y^2 by ``lstsq`` (Algorithm S1)
             around the centroid, RMSE / MAE / R^2 (Eqs. 12-15), normal at the centroid.
  half-open  plane z = a x + b y + c by ``lstsq`` (Eqs. 2-4); points projected onto it; conic
             a x^2 + b xy + c y^2 + d x + e y + f = 0 minimising ||M q|| (smallest right singular
             vector of M, ``svd``); angle theta = atan(b / (a - c)) / 2; points rotated by
             -theta and the conic refitted for centre and semi-axes (Eqs. 5-10); the ellipse
             sampled, rotated back, lifted onto the plane; normal (P2 - P1) x (P3 - P1).
  open       the same with the Kasa circle (``lstsq`` on [x, y, 1] -> -(x^2 + y^2)), |r|.
The samples are lifted onto the fitted plane (the kernel's paper mode reads Algorithm S2 the
same way: with one constant z for every sample the normal would always be the optical axis).
The normal is turned towards the camera (the paper's sign is arbitrary), as ours is.
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402
from PIL import Image  # noqa: E402

STATES = ("closed", "half_open", "open")
SIZES = (1000, 3000, 10000, 50000)
WARM_UP_RUNS = 2
MAX_RUNS = 400


# ---------------------------------------------------------------- input (not timed)


def read_scene(d):
    """depth counts (uint16), mask (uint8), intrinsics dict (pixels, mm per count)."""
    depth = np.array(Image.open(os.path.join(d, "depth.png")))
    if depth.dtype != np.uint16:
        depth = depth.astype(np.uint16)
    mask = np.array(Image.open(os.path.join(d, "mask.png")).convert("L"))
    with open(os.path.join(d, "intrinsics.json")) as f:
        k = json.load(f)
    with open(os.path.join(d, "bench.json")) as f:
        meta = json.load(f)
    if depth.shape != (k["height"], k["width"]) or mask.shape != depth.shape:
        raise SystemExit(f"{d}: depth {depth.shape}, mask {mask.shape}, intrinsics "
                         f"{k['width']}x{k['height']}")
    intr = dict(fx=k["fx"], fy=k["fy"], cx=k["ppx"], cy=k["ppy"],
                unit_mm=k["depth_scale"] * 1000.0)
    return depth, mask, intr, meta


# ---------------------------------------------------------------- pipeline (timed)


def deproject(depth, mask, k):
    """Eq. 1: every masked pixel with a depth measurement -> camera-frame point, mm.

    The masked pixels come from ``np.flatnonzero(mask.ravel() > 0)``: on a boolean vector numpy
    finds them about 14 times faster than ``np.nonzero(mask)`` on the 2-D uint8 mask (1.1 ms
    of an 848 x 480 frame; ``--breakdown`` times both), so the peer is not slowed by an idiom.
    """
    idx = np.flatnonzero(mask.ravel() > 0)
    d = depth.ravel()[idx]
    keep = d > 0
    v, u = np.divmod(idx[keep], mask.shape[1])
    z = d[keep] * k["unit_mm"]
    x = z * (u - k["cx"]) / k["fx"]
    y = z * (v - k["cy"]) / k["fy"]
    return np.column_stack((x, y, z))


def voxel_down_sample(points, voxel_mm):
    """Open3D's voxel_down_sample (mean of the points of every occupied voxel); 0 = off."""
    if voxel_mm <= 0:
        return points
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(points)
    return np.asarray(pcd.voxel_down_sample(voxel_mm).points)


def towards_camera(n, at):
    n = n / np.linalg.norm(n)
    return -n if np.dot(n, at) > 0 else n


def fit_plane(p):
    """z = a x + b y + c, least squares (Eqs. 2-4)."""
    a = np.column_stack((p[:, 0], p[:, 1], np.ones(len(p))))
    return np.linalg.lstsq(a, p[:, 2], rcond=None)[0]


def fit_conic(x, y):
    """a x^2 + b xy + c y^2 + d x + e y + f = 0 minimising ||M q||, ||q|| = 1 (Eq. 5)."""
    m = np.column_stack((x * x, x * y, y * y, x, y, np.ones(len(x))))
    return np.linalg.svd(m, full_matrices=False)[2][-1]


def conic_to_ellipse(q):
    """Centre, semi-axes (major first) and angle of a conic (Eqs. 6-10)."""
    a, b, c, d, e, f = q
    centre = np.linalg.solve(np.array([[2 * a, b], [b, 2 * c]]), -np.array([d, e]))
    f0 = f + 0.5 * (d * centre[0] + e * centre[1])  # the constant with the centre at 0
    l2, l1 = np.linalg.eigvalsh(np.array([[a, b / 2], [b / 2, c]]))  # ascending
    axes = np.sqrt(np.abs(-f0 / np.array([l2, l1])))  # sqrt(-f/l2) >= sqrt(-f/l1)
    theta = 0.5 * np.arctan2(b, a - c)
    return centre, axes, theta


def rot2(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s], [s, c]])


def fit_ellipse(x, y):
    """Conic, rotation by the conic's angle, refit in the rotated frame (Algorithm S2)."""
    _, _, theta = conic_to_ellipse(fit_conic(x, y))
    r = rot2(theta)
    xr, yr = (np.column_stack((x, y)) @ r).T  # rotated by -theta
    centre_r, axes, theta_r = conic_to_ellipse(fit_conic(xr, yr))
    if axes[0] < axes[1]:
        axes = axes[::-1]
        theta_r += np.pi / 2
    return r @ centre_r, axes, theta + theta_r


def fit_circle_kasa(x, y):
    """x^2 + y^2 + D x + E y + F = 0 by least squares; centre (-D/2, -E/2), |r| (S3)."""
    a = np.column_stack((x, y, np.ones(len(x))))
    d, e, f = np.linalg.lstsq(a, -(x * x + y * y), rcond=None)[0]
    centre = np.array([-d / 2, -e / 2])
    return centre, abs(np.sqrt(abs(d * d / 4 + e * e / 4 - f)))


def pose_of(centre, normal, x_hint):
    """Posture frame, Euler ZYX [theta, phi, omega] (R = Rz Ry Rx) and T_mp (Eq. 11)."""
    z = normal / np.linalg.norm(normal)
    x = x_hint - np.dot(x_hint, z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.column_stack((x, y, z))
    euler = np.array([np.arctan2(r[1, 0], r[0, 0]),
                      -np.arcsin(np.clip(r[2, 0], -1.0, 1.0)),
                      np.arctan2(r[2, 1], r[2, 2])])
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = centre
    return euler, t


def estimate(depth, mask, k, state, voxel_mm):
    """Depth + mask -> posture. Returns (centre, normal, euler, T, cloud size, metrics)."""
    return fit_and_pose(voxel_down_sample(deproject(depth, mask, k), voxel_mm), state)


def fit_and_pose(p, state):
    """The fits and the posture of a down-sampled cloud (see the module docs)."""
    metrics = None
    if state == "closed":
        mean = p.mean(axis=0)
        u, v, w = (p - mean).T
        a = np.column_stack((np.ones(len(u)), u, v, u * u, u * v, v * v))
        coef = np.linalg.lstsq(a, w, rcond=None)[0]
        fitted = a @ coef
        res = w - fitted
        metrics = dict(rmse=float(np.sqrt(np.mean(res ** 2))), mae=float(np.mean(np.abs(res))),
                       r2=float(1 - np.sum(res ** 2) / np.sum((w - w.mean()) ** 2)))
        centre = mean + np.array([0.0, 0.0, coef[0]])
        normal = towards_camera(np.array([-coef[1], -coef[2], 1.0]), centre)
        x_hint = np.array([1.0, 0.0, 0.0])
    else:
        pa, pb, pc = fit_plane(p)
        x, y = p[:, 0], p[:, 1]  # projected onto the plane: z is replaced, x and y stay
        if state == "open":
            c2, r = fit_circle_kasa(x, y)
            axes, angle = np.array([r, r]), 0.0
        else:
            c2, axes, angle = fit_ellipse(x, y)
        t = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
        s = np.column_stack((axes[0] * np.cos(t), axes[1] * np.sin(t))) @ rot2(angle).T + c2
        s3 = np.column_stack((s, pa * s[:, 0] + pb * s[:, 1] + pc))
        p1, p2, p3 = s3[0], s3[120], s3[240]
        centre = np.array([c2[0], c2[1], pa * c2[0] + pb * c2[1] + pc])
        normal = towards_camera(np.cross(p2 - p1, p3 - p1), p1)
        x_hint = p1 - centre
    euler, tmp = pose_of(centre, normal, x_hint)
    return centre, normal, euler, tmp, len(p), metrics


# ---------------------------------------------------------------- timing


def time_cell(frame, state, voxel_mm, budget_s, min_runs):
    depth, mask, k = frame
    out = None
    for _ in range(WARM_UP_RUNS):
        out = estimate(depth, mask, k, state, voxel_mm)
    wall, cpu = [], []
    start = time.perf_counter()
    while len(wall) < MAX_RUNS and (len(wall) < min_runs or time.perf_counter() - start < budget_s):
        c0, t0 = time.process_time_ns(), time.perf_counter_ns()
        estimate(depth, mask, k, state, voxel_mm)
        t1, c1 = time.perf_counter_ns(), time.process_time_ns()
        wall.append((t1 - t0) / 1e3)
        cpu.append((c1 - c0) / 1e3)
    wall = np.sort(np.array(wall))
    q = lambda f: float(wall[int(round((len(wall) - 1) * f))])  # noqa: E731
    centre, normal, _, _, n_cloud, metrics = out
    return dict(runs=len(wall), median_us=q(0.5), p10_us=q(0.1), p90_us=q(0.9),
                min_us=float(wall[0]), cpu_over_wall=float(np.sum(cpu) / np.sum(wall)),
                voxels=n_cloud, normal=normal.tolist(), centre_mm=centre.tolist(),
                metrics=metrics, ok=True)


def breakdown(frame, state, voxel_mm, runs=20):
    """Median us of the parts of ``estimate``: the mask scan alone, deprojection (with the
    scan), voxel_down_sample, fits + pose; and, for reference, ``np.nonzero(mask)``."""
    depth, mask, k = frame
    pts = deproject(depth, mask, k)
    down = voxel_down_sample(pts, voxel_mm)
    parts = dict(scan=lambda: np.flatnonzero(mask.ravel() > 0), nonzero_2d=lambda: np.nonzero(mask),
                 deproject=lambda: deproject(depth, mask, k),
                 voxel=lambda: voxel_down_sample(pts, voxel_mm),
                 fit_pose=lambda: fit_and_pose(down, state))
    out = {}
    for name, f in parts.items():
        f()
        t = []
        for _ in range(runs):
            t0 = time.perf_counter_ns()
            f()
            t.append((time.perf_counter_ns() - t0) / 1e3)
        out[name] = float(np.median(t))
    return out


def blas_info():
    try:
        from threadpoolctl import threadpool_info
        return [{k: i.get(k) for k in ("internal_api", "version", "architecture", "num_threads")}
                for i in threadpool_info()]
    except ImportError:
        return []


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenes")
    ap.add_argument("--out", required=True)
    ap.add_argument("--voxels", default="0,1,2,3")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--budget-ms", type=float, default=400)
    ap.add_argument("--min-runs", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="budget 100 ms, at least 3 runs")
    ap.add_argument("--breakdown", action="store_true",
                    help="also time the parts (scan, deprojection, voxels, fits + pose)")
    a = ap.parse_args()
    if a.quick:
        a.budget_ms, a.min_runs = 100, 3
    voxels = [float(v) for v in a.voxels.split(",")]
    sizes = [int(s) for s in a.sizes.split(",")]
    results = []
    print(f"{'scene':>16} {'points':>7} {'voxel':>5} {'median us':>11} {'ns/point':>9}")
    for n in sizes:
        for state in STATES:
            name = f"{n}_{state}"
            depth, mask, k, meta = read_scene(os.path.join(a.scenes, name))
            for v in voxels:
                r = time_cell((depth, mask, k), state, v, a.budget_ms / 1e3, a.min_runs)
                r.update(scene=name, state=state, target_points=n, points=meta["points"],
                         impl="peer", voxel_mm=v)
                if a.breakdown:
                    r["parts_us"] = breakdown((depth, mask, k), state, v)
                results.append(r)
                print(f"{name:>16} {meta['points']:>7} {v:>5g} {r['median_us']:>11.1f} "
                      f"{r['median_us'] * 1e3 / meta['points']:>9.1f}", flush=True)
    doc = dict(impl="peer", python=sys.version.split()[0], numpy=np.__version__,
               open3d=o3d.__version__, platform=platform.platform(), blas=blas_info(),
               env={v: os.environ.get(v) for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                                   "MKL_NUM_THREADS", "OPENBLAS_CORETYPE")},
               results=results)
    with open(a.out, "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
