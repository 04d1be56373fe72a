//! `mouthpose eval`: accuracy over a directory of scenes with ground truth, by state and
//! condition (clean / poor segmentation / spoon), with failures counted as 180 degrees.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use mouthpose_kernel::pipeline::Config;
use mouthpose_kernel::{Mode, StatePolicy};

use super::options::KernelArgs;
use crate::input::{InputSpec, SCENE_TRUTH};
use crate::run;
use crate::truth::{self, Truth};

/// `mouthpose eval` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// A directory of scene directories (each with truth.json).
    pub dir: PathBuf,
    #[command(flatten)]
    /// Kernel configuration (`--state given` is spelled by naming no state: see --given-state).
    pub kernel: KernelArgs,
    /// Use each scene's true state as the given state (the segmenter's class) instead of --state.
    #[arg(long)]
    pub given_state: bool,
    /// Write the table as Markdown to this file too.
    #[arg(long)]
    pub markdown: Option<PathBuf>,
    /// Write one CSV row per scene to this file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

/// One scene's result.
#[derive(Debug, Clone)]
pub struct SceneResult {
    /// Scene directory name.
    pub name: String,
    /// The truth.
    pub truth: Truth,
    /// Errors, or the failure message.
    pub outcome: Result<(truth::Errors, bool, f64), String>,
}

/// The scene directories under `dir` that hold a truth file, sorted.
pub fn scenes(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for entry in
        std::fs::read_dir(dir).with_context(|| format!("{}: cannot list", dir.display()))?
    {
        let p = entry?.path();
        if p.is_dir() && p.join(SCENE_TRUTH).is_file() {
            out.push(p);
        }
    }
    out.sort();
    if out.is_empty() {
        bail!("{}: no scene directories with {SCENE_TRUTH}", dir.display());
    }
    Ok(out)
}

/// Evaluates every scene with `config` (state overridden by the truth if `given_state`).
pub fn evaluate(
    dirs: &[PathBuf],
    args: &KernelArgs,
    given_state: bool,
) -> anyhow::Result<Vec<SceneResult>> {
    let base = args.config();
    let mut results = Vec::with_capacity(dirs.len());
    for d in dirs {
        let truth = Truth::read(&d.join(SCENE_TRUTH))?;
        let config = if given_state {
            Config {
                state: StatePolicy::Given(truth.kernel_state()),
                ..base
            }
        } else {
            base
        };
        let name = d
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let outcome = InputSpec::resolve(d, args.prefer)
            .and_then(|s| s.load())
            .map_err(|e| format!("{e:#}"))
            .and_then(|input| {
                let (r, timing) = run::estimate(&input, &config, args.capacity);
                r.map(|e| (truth::errors(&e, &truth), e.quality.is_low(), timing.total))
                    .map_err(|e| e.to_string())
            });
        results.push(SceneResult {
            name,
            truth,
            outcome,
        });
    }
    Ok(results)
}

/// Summary statistics of one group.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// Scenes.
    pub n: usize,
    /// Failed scenes (typed errors).
    pub failures: usize,
    /// Mean angle error, failures as 180 deg.
    pub mean_deg: f64,
    /// Median angle error (failures as 180).
    pub median_deg: f64,
    /// 95th percentile angle error.
    pub p95_deg: f64,
    /// Mean Euler deviation (successes only).
    pub euler_dev_deg: f64,
    /// Median centre error, mm (successes only).
    pub median_centre_mm: f64,
    /// Fraction with the right state.
    pub state_accuracy: f64,
    /// Fraction flagged low quality.
    pub low_quality: f64,
    /// Mean kernel time, microseconds.
    pub mean_time_us: f64,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// Summarises a group of results.
pub fn summarise<'a>(group: impl Iterator<Item = &'a SceneResult>) -> Summary {
    let (mut angles, mut centres, mut euler, mut times) = (vec![], vec![], vec![], vec![]);
    let (mut n, mut failures, mut state_ok, mut low) = (0, 0, 0, 0);
    for r in group {
        n += 1;
        match &r.outcome {
            Ok((e, is_low, t)) => {
                angles.push(f64::from(e.angle_deg));
                centres.push(f64::from(e.centre_mm));
                euler.push(f64::from(e.euler_dev_deg));
                times.push(*t);
                state_ok += usize::from(e.state_ok);
                low += usize::from(*is_low);
            }
            Err(_) => {
                failures += 1;
                angles.push(180.0);
            }
        }
    }
    let sort = |v: &mut Vec<f64>| v.sort_by(f64::total_cmp);
    sort(&mut angles);
    sort(&mut centres);
    let mean = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    Summary {
        n,
        failures,
        mean_deg: mean(&angles),
        median_deg: quantile(&angles, 0.5),
        p95_deg: quantile(&angles, 0.95),
        euler_dev_deg: mean(&euler),
        median_centre_mm: quantile(&centres, 0.5),
        state_accuracy: if n > 0 {
            state_ok as f64 / n as f64
        } else {
            f64::NAN
        },
        low_quality: if n > 0 {
            low as f64 / n as f64
        } else {
            f64::NAN
        },
        mean_time_us: mean(&times),
    }
}

/// The Markdown table by state x condition.
pub fn table(results: &[SceneResult], title: &str) -> String {
    let mut groups: BTreeMap<(String, String), Vec<&SceneResult>> = BTreeMap::new();
    for r in results {
        groups
            .entry((
                r.truth.kernel_state().as_str().to_string(),
                r.truth.condition().to_string(),
            ))
            .or_default()
            .push(r);
    }
    let mut s = format!("### {title}\n\n");
    s += "| state | condition | n | fail | mean deg | median deg | p95 deg | Euler dev deg | median centre mm | state ok | low quality | time us |\n";
    s += "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    let mut row = |state: &str, cond: &str, m: &Summary| {
        s += &format!(
            "| {state} | {cond} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.0} % | {:.0} % | {:.0} |\n",
            m.n,
            m.failures,
            m.mean_deg,
            m.median_deg,
            m.p95_deg,
            m.euler_dev_deg,
            m.median_centre_mm,
            100.0 * m.state_accuracy,
            100.0 * m.low_quality,
            m.mean_time_us
        );
    };
    for ((state, cond), g) in &groups {
        row(state, cond, &summarise(g.iter().copied()));
    }
    row("all", "all", &summarise(results.iter()));
    s
}

/// Runs `eval`.
pub fn run(args: &EvalArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let dirs = scenes(&args.dir)?;
    let results = evaluate(&dirs, &args.kernel, args.given_state)?;
    let mode = match args.kernel.config().mode {
        Mode::Robust => "robust",
        Mode::Paper => "paper",
    };
    let state = if args.given_state {
        "given".to_string()
    } else {
        format!("{:?}", args.kernel.state).to_lowercase()
    };
    let title = format!(
        "{} scenes, {mode} mode, voxel {} mm, state {state}",
        results.len(),
        args.kernel.voxel_mm
    );
    let t = table(&results, &title);
    write!(out, "{t}")?;
    if let Some(p) = &args.markdown {
        std::fs::write(p, &t).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.csv {
        let mut csv = String::from("scene,state,condition,shape,tilt_deg,ok,angle_deg,euler_dev_deg,centre_mm,state_ok,low_quality,time_us,error\n");
        for r in &results {
            let base = format!(
                "{},{},{},{},{:.2}",
                r.name,
                r.truth.kernel_state().as_str(),
                r.truth.condition(),
                r.truth.shape.as_deref().unwrap_or(""),
                r.truth.tilt_deg()
            );
            match &r.outcome {
                Ok((e, low, t)) => {
                    csv += &format!(
                        "{base},true,{:.4},{:.4},{:.4},{},{},{:.1},\n",
                        e.angle_deg, e.euler_dev_deg, e.centre_mm, e.state_ok, low, t
                    )
                }
                Err(msg) => csv += &format!("{base},false,,,,,,,\"{}\"\n", msg.replace('"', "'")),
            }
        }
        std::fs::write(p, csv).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
