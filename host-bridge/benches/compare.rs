//! End-to-end timing of our pipeline (depth + mask -> posture) on the benchmark scenes, in a
//! dedicated loop: the side of `scripts/bench.sh` that the Python peer
//! (`scripts/peer/peer.py`) is compared with. Not a criterion bench: it writes the scenes the
//! peer reads and a JSON file of medians that `scripts/peer/report.py` joins with the peer's.
//!
//! ```text
//! cargo bench -p mouthpose --bench compare -- [OPTIONS]
//!   --write-scenes DIR   generate the scenes into DIR (one sub-directory each) and stop
//!   --scenes DIR         time the scenes in DIR (default: generate them in memory)
//!   --out FILE           write the results as JSON
//!   --voxels LIST        voxel edges, mm (default 0,1,2,3)
//!   --sizes LIST         target point counts (default 1000,3000,10000,50000)
//!   --budget-ms MS       time budget per (scene, mode, voxel) cell (default 400)
//!   --min-runs N         at least N timed runs per cell (default 7)
//!   --quick              budget 100 ms, at least 3 runs
//!   --no-runs            time only the row feed (not the masked-run feed `mouthpose fit` uses)
//! ```
//!
//! One run = `Estimator::begin` + the frame + `finish` (gating, fits, pose), on an estimator
//! whose storage is reused from run to run as on a device; file reading is not timed. The
//! frame goes in two ways, both through the kernel's public API:
//! - `ours_<mode>`: every image row through `push_depth_row` (the kernel's row interface, as
//!   a device streaming whole rows would use it): the kernel looks at every pixel;
//! - `ours_<mode>_runs`: the runs of masked pixels, found 16 mask bytes at a time
//!   (`run::masked_runs`, timed too), through `push_depth_run`, as `mouthpose fit` does
//!   (`run::feed`, fourth session on): the same points in the same order, so the same
//!   estimate, without the per-pixel scan in the kernel.
//!
//! Both modes get the mouth state, as the paper's segmenter gives it (and as the peer gets
//! it). Under `cargo test` (no `--bench` argument) it runs every mode and feed once on the 1k
//! scenes and checks that both feeds give the same estimate.

mod support;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use mouthpose::input::{Input, InputSpec, Prefer};
use mouthpose::run;
use mouthpose::skin_ring::DEFAULT_RING;
use mouthpose::synth::MouthState;
use mouthpose_kernel::pipeline::{Config, Estimator};
use mouthpose_kernel::voxel::{Anchor, Voxel};
use mouthpose_kernel::{Error, Estimate, Mode, StatePolicy};
use serde_json::{json, Value};
use support::BenchScene;

/// Warm-up runs before timing (first-touch of the storage, caches).
const WARM_UP_RUNS: usize = 2;
/// At most this many timed runs per cell.
const MAX_RUNS: usize = 400;

#[derive(Debug)]
struct Options {
    write_scenes: Option<PathBuf>,
    scenes: Option<PathBuf>,
    out: Option<PathBuf>,
    voxels_mm: Vec<f32>,
    sizes: Vec<usize>,
    budget: Duration,
    min_runs: usize,
    runs_feed: bool,
}

fn list<T: std::str::FromStr>(flag: &str, v: Option<String>) -> anyhow::Result<Vec<T>> {
    let v = v.with_context(|| format!("{flag} needs a value"))?;
    v.split(',')
        .map(|t| {
            t.trim()
                .parse()
                .map_err(|_| anyhow::anyhow!("{flag}: '{t}' is not a number"))
        })
        .collect()
}

fn parse_args() -> anyhow::Result<Options> {
    let mut o = Options {
        write_scenes: None,
        scenes: None,
        out: None,
        voxels_mm: support::VOXELS_MM.to_vec(),
        sizes: support::SIZES.to_vec(),
        budget: Duration::from_millis(400),
        min_runs: 7,
        runs_feed: true,
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--write-scenes" => o.write_scenes = args.next().map(PathBuf::from),
            "--scenes" => o.scenes = args.next().map(PathBuf::from),
            "--out" => o.out = args.next().map(PathBuf::from),
            "--voxels" => o.voxels_mm = list("--voxels", args.next())?,
            "--sizes" => o.sizes = list("--sizes", args.next())?,
            "--budget-ms" => o.budget = Duration::from_millis(list("--budget-ms", args.next())?[0]),
            "--min-runs" => o.min_runs = list("--min-runs", args.next())?[0],
            "--no-runs" => o.runs_feed = false,
            "--quick" => {
                o.budget = Duration::from_millis(100);
                o.min_runs = 3;
            }
            // Passed by `cargo bench`; criterion-style filters and flags are ignored.
            "--bench" => {}
            other if other.starts_with("--") => bail!("unknown option {other}"),
            _ => {}
        }
    }
    if o.voxels_mm.is_empty() || o.sizes.is_empty() {
        bail!("--voxels and --sizes need at least one value");
    }
    Ok(o)
}

/// A scene as the timing loop needs it.
struct Timed {
    name: String,
    state: MouthState,
    target_points: usize,
    points: usize,
    input: Input,
}

fn from_bench(s: BenchScene) -> Timed {
    Timed {
        name: s.name,
        state: s.state,
        target_points: s.target_points,
        points: s.points,
        input: s.input,
    }
}

/// Reads the scenes `--write-scenes` wrote, through the same reader as `mouthpose fit DIR`.
fn load_scenes(dir: &Path, sizes: &[usize]) -> anyhow::Result<Vec<Timed>> {
    let mut out = Vec::new();
    for &n in sizes {
        for &state in &MouthState::ALL {
            let d = dir.join(format!("{n}_{}", state.name()));
            let input = InputSpec::resolve(&d, Prefer::Depth)?.load()?;
            let meta: Value = serde_json::from_str(
                &std::fs::read_to_string(d.join(support::SCENE_META))
                    .with_context(|| format!("{}: no {}", d.display(), support::SCENE_META))?,
            )?;
            let points = meta["points"].as_u64().context("bench.json: points")? as usize;
            out.push(Timed {
                name: format!("{n}_{}", state.name()),
                state,
                target_points: n,
                points,
                input,
            });
        }
    }
    Ok(out)
}

/// How the frame reaches the kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Feed {
    /// Whole rows, `push_depth_row` (the kernel's row interface).
    Rows,
    /// Runs of masked pixels, `push_depth_run` (what `mouthpose fit` does: `run::feed`).
    Runs,
}

fn one_run(
    est: &mut Estimator<Vec<Voxel>>,
    input: &Input,
    cfg: &Config,
    feed: Feed,
) -> Result<Estimate, Error> {
    est.begin(cfg)?;
    match (feed, input) {
        (
            Feed::Rows,
            Input::Depth {
                depth,
                mask,
                intrinsics,
            },
        ) => {
            let w = depth.width as usize;
            for v in 0..depth.height as usize {
                let (d, m) = (
                    &depth.data[v * w..(v + 1) * w],
                    &mask.data[v * w..(v + 1) * w],
                );
                est.push_depth_row(intrinsics, v as u16, d, m)?;
            }
            run::feed_skin(est, input, DEFAULT_RING)?;
        }
        _ => run::feed(est, input, Some(DEFAULT_RING))?,
    }
    est.finish()
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

/// Times one (scene, mode, voxel) cell: median of repeated runs, microseconds.
fn time_cell(
    scene: &Timed,
    mode: Mode,
    feed: Feed,
    voxel_mm: f32,
    budget: Duration,
    min_runs: usize,
) -> Value {
    let cfg = Config {
        voxel_mm,
        anchor: Anchor::World,
        mode,
        state: StatePolicy::Given(support::kernel_state(scene.state)),
    };
    let mut est = Estimator::from_storage(run::storage_for(&scene.input, None));
    let mut last = one_run(&mut est, &scene.input, &cfg, feed);
    for _ in 1..WARM_UP_RUNS {
        last = one_run(&mut est, &scene.input, &cfg, feed);
    }
    let mut us = Vec::new();
    let start = Instant::now();
    while us.len() < MAX_RUNS && (us.len() < min_runs || start.elapsed() < budget) {
        let t0 = Instant::now();
        let r = one_run(&mut est, &scene.input, &cfg, feed);
        us.push(t0.elapsed().as_secs_f64() * 1e6);
        std::hint::black_box(&r);
    }
    us.sort_by(f64::total_cmp);
    let mode_name = match mode {
        Mode::Robust => "robust",
        Mode::Paper => "paper",
    };
    let mut v = json!({
        "scene": scene.name,
        "state": scene.state.name(),
        "target_points": scene.target_points,
        "points": scene.points,
        "impl": match feed {
            Feed::Rows => format!("ours_{mode_name}"),
            Feed::Runs => format!("ours_{mode_name}_runs"),
        },
        "voxel_mm": voxel_mm,
        "runs": us.len(),
        "median_us": percentile(&us, 0.5),
        "p10_us": percentile(&us, 0.1),
        "p90_us": percentile(&us, 0.9),
        "min_us": us[0],
    });
    match last {
        Ok(e) => {
            v["ok"] = json!(true);
            v["voxels"] = json!(e.points.voxels);
            v["normal"] = json!(e.pose.normal);
            v["centre_mm"] = json!(e.pose.centre_mm);
        }
        Err(e) => {
            v["ok"] = json!(false);
            v["error"] = json!(e.to_string());
        }
    }
    v
}

fn main() -> anyhow::Result<()> {
    let o = parse_args()?;
    if !support::bench_mode() {
        // `cargo test`: every mode and feed once on the smallest scenes; they must work, and
        // both feeds must give the same estimate.
        let scenes = support::scenes(&support::SIZES[..1]);
        for s in scenes.into_iter().map(from_bench) {
            for mode in [Mode::Robust, Mode::Paper] {
                let rows = time_cell(&s, mode, Feed::Rows, 1.0, Duration::ZERO, 1);
                let runs = time_cell(&s, mode, Feed::Runs, 1.0, Duration::ZERO, 1);
                if rows["ok"] != json!(true) {
                    bail!("{} {mode:?}: {}", s.name, rows["error"]);
                }
                for key in ["ok", "voxels", "normal", "centre_mm"] {
                    if rows[key] != runs[key] {
                        bail!("{} {mode:?}: {key} differs between the feeds", s.name);
                    }
                }
            }
        }
        println!("compare: 1k scenes estimated in both modes, row and run feeds agree");
        return Ok(());
    }
    if let Some(dir) = &o.write_scenes {
        for s in support::scenes(&o.sizes) {
            s.write(&dir.join(&s.name))?;
            println!(
                "{:>16}: {:>6} points ({:>6} masked px), {}x scale, mouth at {:.1} mm",
                s.name, s.points, s.masked_px, s.scale, s.z_mm
            );
        }
        return Ok(());
    }
    let scenes = match &o.scenes {
        Some(dir) => load_scenes(dir, &o.sizes)?,
        None => support::scenes(&o.sizes)
            .into_iter()
            .map(from_bench)
            .collect(),
    };
    let mut results = Vec::new();
    println!(
        "{:>16} {:>7} {:>11} {:>5} {:>11} {:>11}",
        "scene", "points", "mode", "voxel", "median us", "ns/point"
    );
    let feeds: &[Feed] = if o.runs_feed {
        &[Feed::Rows, Feed::Runs]
    } else {
        &[Feed::Rows]
    };
    for s in &scenes {
        for &v in &o.voxels_mm {
            for (mode, &feed) in [Mode::Robust, Mode::Paper]
                .into_iter()
                .flat_map(|m| feeds.iter().map(move |f| (m, f)))
            {
                let r = time_cell(s, mode, feed, v, o.budget, o.min_runs);
                let med = r["median_us"].as_f64().unwrap_or(f64::NAN);
                println!(
                    "{:>16} {:>7} {:>11} {:>5} {:>11.1} {:>11.1}{}",
                    s.name,
                    s.points,
                    r["impl"].as_str().unwrap_or("").trim_start_matches("ours_"),
                    v,
                    med,
                    med * 1e3 / s.points as f64,
                    if r["ok"] == json!(true) {
                        String::new()
                    } else {
                        format!("  ({})", r["error"].as_str().unwrap_or("error"))
                    }
                );
                results.push(r);
            }
        }
    }
    if let Some(out) = &o.out {
        let doc = json!({
            "impl": "ours",
            "note": "Estimator::begin + the frame (rows: push_depth_row per image row; runs: push_depth_run per masked run) + finish; storage reused; state given",
            "results": results,
        });
        std::fs::write(out, format!("{doc:#}\n"))
            .with_context(|| format!("{}: cannot write", out.display()))?;
    }
    Ok(())
}
