"""Joins our timings (host-bridge/benches/compare.rs) with the peer's (peer.py): comparison
table with the ratio peer / ours, linearity (ns per point, log-log slope), the criterion
stage medians if present, and the scaling plots.

usage: report.py --ours R1.json [R2.json ...] --peer P1.json [P2.json ...]
                 [--criterion DIR] [--md OUT.md] [--figures DIR] [--goal 30]

Several rounds of each side may be given (scripts/bench.sh alternates them); per cell the
smallest of the rounds' medians is kept, the round least disturbed by other load.
"""

import argparse
import json
import math
import os
import sys

import numpy as np

IMPLS = ("peer", "ours_paper", "ours_paper_runs", "ours_robust", "ours_robust_runs")
OURS = IMPLS[1:]
LABEL = {"peer": "peer (Python, Open3D, numpy)", "ours_paper": "ours, paper mode",
         "ours_paper_runs": "ours, paper mode, run feed",
         "ours_robust": "ours, robust mode", "ours_robust_runs": "ours, robust mode, run feed"}
STATES = ("closed", "half_open", "open")
SHORT = {"ours_paper": "paper", "ours_paper_runs": "paper, runs", "ours_robust": "robust",
         "ours_robust_runs": "robust, runs"}


def load(paths):
    cells, meta = {}, []
    for p in paths:
        with open(p) as f:
            doc = json.load(f)
        meta.append({k: v for k, v in doc.items() if k != "results"})
        for r in doc["results"]:
            key = (r["impl"], r["target_points"], r["state"], float(r["voxel_mm"]))
            old = cells.get(key)
            best_min = min(r["min_us"], old["best_min_us"]) if old else r["min_us"]
            if old is None or (r.get("ok") and r["median_us"] < old["median_us"]):
                cells[key] = r
            cells[key]["best_min_us"] = best_min
    return cells, meta


def gmean(xs):
    xs = [x for x in xs if x and x > 0 and math.isfinite(x)]
    return math.exp(sum(math.log(x) for x in xs) / len(xs)) if xs else float("nan")


def angle_deg(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) /
                                              np.linalg.norm(b), -1, 1))))


def slope(points, times):
    """Least-squares slope of log(time) against log(points): 1 = linear."""
    x, y = np.log(np.asarray(points, float)), np.log(np.asarray(times, float))
    return float(np.polyfit(x, y, 1)[0])


def criterion_medians(root):
    """{(group, function, value): median ns} from criterion's new/ directories."""
    out = {}
    if not root or not os.path.isdir(root):
        return out
    for d, _, files in os.walk(root):
        if os.path.basename(d) != "new" or "estimates.json" not in files:
            continue
        with open(os.path.join(d, "benchmark.json")) as f:
            b = json.load(f)
        with open(os.path.join(d, "estimates.json")) as f:
            e = json.load(f)
        out[(b["group_id"], b.get("function_id"), b.get("value_str"))] = \
            e["median"]["point_estimate"]
    return out


def fmt_ms(us):
    return "-" if us is None or not math.isfinite(us) else f"{us / 1e3:.3f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ours", nargs="+", required=True)
    ap.add_argument("--peer", nargs="+", required=True)
    ap.add_argument("--criterion")
    ap.add_argument("--md")
    ap.add_argument("--figures")
    ap.add_argument("--goal", type=float, default=30.0)
    a = ap.parse_args()

    ours, _ = load(a.ours)
    peer, peer_meta = load(a.peer)
    cells = {**ours, **peer}
    sizes = sorted({k[1] for k in cells})
    voxels = sorted({k[3] for k in cells})

    def cell(impl, n, s, v):
        return cells.get((impl, n, s, v))

    def med(impl, n, s, v):
        c = cell(impl, n, s, v)
        return c["median_us"] if c and c.get("ok") else float("nan")

    md = []
    say = lambda line="": (print(line), md.append(line))  # noqa: E731

    pm = peer_meta[0] if peer_meta else {}
    blas = ", ".join(f"{b.get('internal_api')} {b.get('version')} {b.get('architecture')} "
                     f"{b.get('num_threads')} thread(s)" for b in pm.get("blas", []))
    cpu_wall = [c.get("cpu_over_wall") for k, c in peer.items() if c.get("cpu_over_wall")]
    say(f"Peer: Python {pm.get('python')}, numpy {pm.get('numpy')}, Open3D {pm.get('open3d')}, "
        f"BLAS {blas or 'unknown'}; peer CPU time / wall time {min(cpu_wall):.2f}-"
        f"{max(cpu_wall):.2f} (1.00 = one core busy).")
    say()

    # ---- full table per voxel size
    present = [i for i in OURS if any(k[0] == i for k in cells)]
    for v in voxels:
        say(f"#### Voxel {v:g} mm: median ms per frame; ratio = peer / ours")
        say()
        say("| points | state | cloud | peer | " + " | ".join(SHORT[i] for i in present) +
            " | " + " | ".join(f"peer / {SHORT[i]}" for i in present) + " | normal, peer vs paper |")
        say("| ---: | --- | ---: | ---: |" + " ---: |" * (2 * len(present) + 1))
        for n in sizes:
            for s in STATES:
                p, q = cell("peer", n, s, v), cell("ours_paper", n, s, v)
                if not p:
                    continue
                tp = med("peer", n, s, v)
                ts = [med(i, n, s, v) for i in present]
                ang = angle_deg(p["normal"], q["normal"]) if q and q.get("ok") else float("nan")
                say(f"| {p['points']:,} | {s} | {p['voxels']:,} | {fmt_ms(tp)} | " +
                    " | ".join(fmt_ms(t) for t in ts) + " | " +
                    " | ".join(f"{tp / t:.1f}x" if math.isfinite(t) else "-" for t in ts) +
                    f" | {ang:.2f} deg |")
        say()

    # ---- ratio summary
    say("#### Ratio peer / ours: geometric mean of the three states per size")
    say()
    say("| ours | voxel | " + " | ".join(f"{n:,}" for n in sizes) +
        " | all sizes | min | cells >= goal |")
    say("| --- | ---: |" + " ---: |" * (len(sizes) + 3))
    for impl in present:
        for v in voxels:
            per, alls = [], []
            for n in sizes:
                rs = [med("peer", n, s, v) / med(impl, n, s, v) for s in STATES]
                rs = [x for x in rs if math.isfinite(x)]
                alls += rs
                per.append(f"{gmean(rs):.1f}x")
            met = sum(x >= a.goal for x in alls)
            say(f"| {LABEL[impl]} | {v:g} mm | " + " | ".join(per) +
                f" | {gmean(alls):.1f}x | {min(alls):.1f}x | {met} of {len(alls)} |")
    say()
    def fastest(impl, n, s, v):
        c = cell(impl, n, s, v)
        return c["best_min_us"] if c and c.get("ok") else float("nan")

    for impl in present:
        rs = [med("peer", n, s, v) / med(impl, n, s, v) for n in sizes for s in STATES
              for v in voxels]
        rs = [x for x in rs if math.isfinite(x)]
        ms = [fastest("peer", n, s, v) / fastest(impl, n, s, v) for n in sizes for s in STATES
              for v in voxels]
        ms = [x for x in ms if math.isfinite(x)]
        met = sum(x >= a.goal for x in rs)
        say(f"- {LABEL[impl]}: ratio of medians {min(rs):.1f}x-{max(rs):.1f}x, geometric mean "
            f"{gmean(rs):.1f}x, the {a.goal:g}x goal met in {met} of {len(rs)} cells; ratio of "
            f"the fastest runs {min(ms):.1f}x-{max(ms):.1f}x, geometric mean {gmean(ms):.1f}x, "
            f"goal met in {sum(x >= a.goal for x in ms)}.")
    say()

    # ---- where the peer's time goes
    if any("parts_us" in c for k, c in peer.items()):
        say("#### The peer's time by part (median us; voxel 1 mm, or the first size given)")
        say()
        v1 = 1.0 if 1.0 in voxels else voxels[0]
        say("| points | state | whole | mask scan | deprojection (with the scan) | "
            "voxel_down_sample | fits + pose | for reference: np.nonzero(mask) |")
        say("| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
        for n in sizes:
            for s in STATES:
                c = cell("peer", n, s, v1)
                if c and "parts_us" in c:
                    q = c["parts_us"]
                    say(f"| {c['points']:,} | {s} | {c['median_us']:,.0f} | {q['scan']:,.0f} | "
                        f"{q['deproject']:,.0f} | {q['voxel']:,.0f} | {q['fit_pose']:,.0f} | "
                        f"{q['nonzero_2d']:,.0f} |")
        say()

    # ---- linearity
    say("#### Linearity: ns per input point (mean over the three states) and log-log slope")
    say()
    say("| implementation | voxel | " + " | ".join(f"{n:,}" for n in sizes) +
        " | slope (1 = linear) |")
    say("| --- | ---: |" + " ---: |" * len(sizes) + " ---: |")
    slopes = {}
    for impl in IMPLS:
        for v in voxels:
            xs, ys, per = [], [], []
            for n in sizes:
                vals = []
                for s in STATES:
                    c = cell(impl, n, s, v)
                    if c and c.get("ok"):
                        xs.append(c["points"])
                        ys.append(c["median_us"])
                        vals.append(c["median_us"] * 1e3 / c["points"])
                per.append(f"{np.mean(vals):,.0f}" if vals else "-")
            if len(set(xs)) > 1:
                slopes[(impl, v)] = slope(xs, ys)
                say(f"| {LABEL[impl]} | {v:g} mm | " + " | ".join(per) +
                    f" | {slopes[(impl, v)]:.2f} |")
    say()

    crit = criterion_medians(a.criterion)
    if crit:
        say("#### Stages (criterion medians, half-open scene of each size; us)")
        say()
        by_row = {}
        for (g, f, x) in crit:
            if g != "e2e" and x and x.isdigit():
                by_row.setdefault((g, f), []).append(int(x))
        rows = sorted(r for r, xs in by_row.items() if len(xs) > 1)
        vals = sorted({x for r in rows for x in by_row[r]})
        say("| stage | " + " | ".join(f"{x:,} pts" for x in vals) + " | slope |")
        say("| --- |" + " ---: |" * len(vals) + " ---: |")
        for g, f in rows:
            xs = [(x, crit.get((g, f, str(x)))) for x in vals]
            xs = [(x, t) for x, t in xs if t is not None]
            if not xs:
                continue
            sl = f"{slope(*zip(*xs)):.2f}" if len(xs) > 1 else "-"
            cells_txt = [f"{crit[(g, f, str(x))] / 1e3:,.1f}" if (g, f, str(x)) in crit else "-"
                         for x in vals]
            say(f"| {g}/{f} | " + " | ".join(cells_txt) + f" | {sl} |")
        say()
        for (g, f, x), t in sorted(crit.items(), key=lambda kv: str(kv[0])):
            name = g if f is None else f"{g}/{f}"
            if not (x and x.isdigit()):
                say(f"- `{name}` (size-independent): {t:,.0f} ns")
            elif len(by_row.get((g, f), [])) == 1:
                say(f"- `{name}/{x}` ({x} points): {t / 1e3:,.1f} us")
        e2e = sorted({f for g, f, _ in crit if g == "e2e"})
        if e2e:
            say()
            say("criterion `e2e` (three frames per iteration, ms per frame):")
            say()
            vals_e = sorted({int(x) for g, _, x in crit if g == "e2e"})
            say("| mode/voxel | " + " | ".join(f"{x:,}" for x in vals_e) + " |")
            say("| --- |" + " ---: |" * len(vals_e))
            for f in e2e:
                say(f"| {f} | " + " | ".join(
                    f"{crit[('e2e', f, str(x))] / 3e6:.3f}" if ('e2e', f, str(x)) in crit
                    else "-" for x in vals_e) + " |")
        say()

    if a.md:
        with open(a.md, "w") as f:
            f.write("\n".join(md) + "\n")
    if a.figures:
        plot(a.figures, cells, sizes, voxels, crit, a.goal)


def plot(outdir, cells, sizes, voxels, crit, goal):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(outdir, exist_ok=True)
    style = {"peer": ("tab:red", "o", "-"), "ours_paper": ("tab:blue", "s", "-"),
             "ours_paper_runs": ("tab:blue", "s", "--"), "ours_robust": ("tab:green", "^", "-"),
             "ours_robust_runs": ("tab:green", "^", "--")}
    fig, axes = plt.subplots(1, len(voxels), figsize=(4.2 * len(voxels), 4.6), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, v in zip(axes, voxels):
        for impl in IMPLS:
            col, mk, ls = style[impl]
            pts = [(c["points"], c["median_us"] / 1e3) for (i, n, s, vv), c in cells.items()
                   if i == impl and vv == v and c.get("ok")]
            if not pts:
                continue
            x, y = zip(*sorted(pts))
            ax.scatter(x, y, color=col, marker=mk, s=14, alpha=0.6,
                       facecolors="none" if ls == "--" else col)
            per = [(n, gmean([c["median_us"] / 1e3 for (i, nn, s, vv), c in cells.items()
                              if i == impl and nn == n and vv == v and c.get("ok")]))
                   for n in sizes]
            ax.plot(*zip(*per), color=col, ls=ls, label=LABEL[impl])
        ref_x = np.array([sizes[0], sizes[-1]], float)
        ax.plot(ref_x, 0.01 * ref_x / ref_x[0], "k:", lw=1, label="slope 1 (linear)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"voxel {v:g} mm" if v else "no down-sampling")
        ax.set_xlabel("points (valid masked pixels)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("median ms per frame, depth + mask to posture")
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle("End-to-end cost vs points, one thread (scripts/bench.sh). Frames: 848x480 "
                 "up to 10k points, 1696x960 at 50k")
    fig.tight_layout()
    fig.savefig(os.path.join(outdir, "bench_scaling.png"), dpi=80)
    plt.close(fig)

    colours = dict(zip(voxels, ("tab:purple", "tab:orange", "tab:cyan", "tab:brown")))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), sharey=True)
    for ax, mode in zip(axes, ("paper", "robust")):
        for impl, ls in ((f"ours_{mode}", "-"), (f"ours_{mode}_runs", "--")):
            for v in voxels:
                per = []
                for n in sizes:
                    rs = [cells[("peer", n, s, v)]["median_us"] / cells[(impl, n, s, v)]["median_us"]
                          for s in STATES if ("peer", n, s, v) in cells and
                          (impl, n, s, v) in cells and cells[(impl, n, s, v)].get("ok")]
                    per.append((n, gmean(rs)))
                if any(math.isfinite(y) for _, y in per):
                    ax.plot(*zip(*per), ls, color=colours.get(v), marker="o", ms=3,
                            label=f"{'run feed' if ls == '--' else 'row feed'}, {v:g} mm")
        ax.axhline(goal, color="k", lw=1, ls=":")
        ax.text(sizes[0], goal * 1.08, f"goal {goal:g}x", fontsize=8)
        ax.axhline(1, color="grey", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("points (valid masked pixels)")
        ax.set_title(f"peer time / our time, {mode} mode")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    axes[0].set_ylabel("speed-up (geometric mean of 3 states)")
    fig.tight_layout()
    fig.savefig(os.path.join(outdir, "bench_ratio.png"), dpi=80)
    plt.close(fig)

    series = {}
    for (g, f, x), t in crit.items():
        if g not in ("e2e", "fit_contour") and x and x.isdigit():
            series.setdefault(g, {}).setdefault(f, []).append((int(x), t / 1e3))
    if series:
        groups = [g for g in ("deproject", "voxel", "fit", "finish") if g in series]
        fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 4.4))
        axes = np.atleast_1d(axes)
        for ax, g in zip(axes, groups):
            xs = []
            for f, pts in sorted(series[g].items()):
                pts.sort()
                xs += [x for x, _ in pts]
                ax.plot(*zip(*pts), marker="o", ms=3, label=f)
            lo, hi = min(xs), max(xs)
            y0 = min(t for pts in series[g].values() for _, t in pts)
            ax.plot([lo, hi], [y0, y0 * hi / lo], "k:", lw=1, label="slope 1")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("points")
            ax.set_title(g)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        axes[0].set_ylabel("criterion median, us")
        fig.suptitle("Kernel stages vs points (cargo bench --bench stages; half-open scenes)")
        fig.tight_layout()
        fig.savefig(os.path.join(outdir, "bench_stages.png"), dpi=80)
        plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
