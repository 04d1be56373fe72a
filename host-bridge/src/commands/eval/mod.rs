//! `mouthpose eval`: accuracy over a directory of scenes with ground truth (`synth` output or
//! recorded data in the same layout, docs/GROUND_TRUTH.md), for several modes and voxel sizes
//! side by side, in tables like the paper's (Tables IV-VI: by state and voxel size) and by
//! perturbation, head tilt and mouth shape.
//!
//! - [`jobs`]: the scenes, the configurations (mode x voxel size) and the parallel run;
//! - [`stats`]: one group's summary (mean / median / p95 angle error, Euler deviation, centre
//!   error, quadric fit, failures, time per frame) and the failure convention;
//! - [`tables`]: the groups of each table and their Markdown;
//! - [`csv`]: `results.csv` (one row per scene x mode x voxel size) and one summary CSV per
//!   table;
//! - [`plots`]: error against head tilt, and the error CDF.
//!
//! # Conventions
//! - *Angle error*: the angle between the estimated and the true normal, degrees. *Euler
//!   deviation*: the paper's Eqs. 17-18, degrees. *Centre error*: the distance between the
//!   estimated and the true centre, mm.
//! - A *failure* is a typed kernel error (no estimate). It is counted in `fail`, left out of
//!   every mean (angle, Euler, centre, fit metrics) and of the centre median, and ranked worse
//!   than any error (`+inf`) in the angle median and p95 and in the CDF plot. A median or p95
//!   that lands on a failure is shown as `∞` (`inf` in the CSVs).
//! - Quantiles interpolate linearly between order statistics (`numpy.quantile`'s default).
//! - *Time per frame*, ms, over every run of the group, failed ones included (median in the
//!   tables, mean too in the CSVs), two ways: the kernel's wall-clock time
//!   (`run::Timing::total`: deprojection and voxel accumulation plus everything after, file
//!   reading excluded, as `fit --json` reports it), and the thread's CPU time over the whole
//!   `run::estimate` call (`CLOCK_THREAD_CPUTIME_ID`, Unix; it adds the host's voxel storage,
//!   about 0.1-0.2 ms). Wall-clock time grows when other processes hold the cores, CPU time does
//!   not, so the tables show CPU time where there is a clock for it. Timings vary from run to
//!   run; every other number is the same whatever the number of threads (`RAYON_NUM_THREADS`).

pub mod csv;
pub mod jobs;
pub mod plots;
pub mod stats;
pub mod tables;

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;

use super::options::{parse_capacity, parse_voxel_mm, AnchorArg, ModeArg, StateArg};
use crate::input::Prefer;

pub use jobs::{discover, evaluate, Plan, Run, Scene};
pub use stats::Summary;
pub use tables::Table;

/// `mouthpose eval` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// A directory of scene directories (each with truth.json).
    pub dir: PathBuf,
    /// Algorithms to run, side by side, comma-separated.
    #[arg(
        long = "modes",
        visible_alias = "mode",
        value_name = "LIST",
        value_enum,
        value_delimiter = ',',
        default_value = "robust,paper"
    )]
    pub modes: Vec<ModeArg>,
    /// Voxel edges, mm, comma-separated; 0 = no down-sampling (the paper used 1, 2 and 3). The
    /// first is the one the tilt, shape and state x perturbation tables and the tilt plot use.
    #[arg(
        long = "voxels",
        visible_alias = "voxel",
        value_name = "MM,...",
        value_delimiter = ',',
        default_value = "1",
        allow_negative_numbers = true,
        value_parser = parse_voxel_mm
    )]
    pub voxels_mm: Vec<f32>,
    /// Use each scene's true state as the given state (the segmenter's class) instead of --state.
    #[arg(long)]
    pub given_state: bool,
    /// Mouth state when not --given-state: classified from the geometry, or one given state.
    #[arg(long, value_enum, default_value_t = StateArg::Auto)]
    pub state: StateArg,
    /// Voxel grid anchoring.
    #[arg(long, value_enum, default_value_t = AnchorArg::World)]
    pub anchor: AnchorArg,
    /// Voxel grid capacity in cells, 1 to 16777216 (default: room for every point; 4096 = the
    /// firmware's). 20 bytes per cell.
    #[arg(long, value_name = "CELLS", value_parser = parse_capacity)]
    pub capacity: Option<usize>,
    /// For scene directories holding both, read the depth frame or the cloud.
    #[arg(long, value_enum, default_value_t = Prefer::Depth)]
    pub prefer: Prefer,
    /// Depth frames: leave out the skin ring around the mouth mask (the lips alone).
    #[arg(long)]
    pub no_skin: bool,
    /// Write tables.md, results.csv, one summary CSV per table, error_vs_tilt.png and
    /// error_cdf.png into this directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write the tables as Markdown to this file too.
    #[arg(long, value_name = "FILE")]
    pub markdown: Option<PathBuf>,
    /// Write one CSV row per scene x mode x voxel size to this file.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// No progress bar (it is hidden anyway when stderr is not a terminal) and no summary line.
    #[arg(long, short)]
    pub quiet: bool,
}

/// The file names written into `--out`.
pub mod files {
    /// All tables, Markdown.
    pub const TABLES_MD: &str = "tables.md";
    /// One row per scene x mode x voxel size.
    pub const RESULTS_CSV: &str = "results.csv";
    /// Angle error against head tilt.
    pub const ERROR_VS_TILT_PNG: &str = "error_vs_tilt.png";
    /// Empirical CDF of the angle error.
    pub const ERROR_CDF_PNG: &str = "error_cdf.png";
}

fn write_file(path: &std::path::Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))
}

/// Runs `eval`: the tables go to `out` (Markdown), the files to `--out`, `--markdown`, `--csv`.
pub fn run(args: &EvalArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let plan = Plan::from_args(args)?;
    if args.out.is_some() {
        // A missing font is one clear error before the run, not after it.
        crate::figure::check_font()?;
    }
    let started = Instant::now();
    let scenes = discover(&args.dir)?;
    let runs = evaluate(&scenes, &plan, !args.quiet)?;
    let wall_s = started.elapsed().as_secs_f64();

    let tables = tables::build(&scenes, &plan, &runs);
    let markdown = tables::markdown(&args.dir, &scenes, &plan, &tables);
    write!(out, "{markdown}")?;
    let results = csv::results(&scenes, &plan, &runs);
    if let Some(p) = &args.markdown {
        write_file(p, &markdown)?;
    }
    if let Some(p) = &args.csv {
        write_file(p, &results)?;
    }
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create directory", dir.display()))?;
        write_file(&dir.join(files::TABLES_MD), &markdown)?;
        write_file(&dir.join(files::RESULTS_CSV), &results)?;
        for t in &tables {
            write_file(&dir.join(format!("{}.csv", t.id)), &csv::summary(t, &plan))?;
        }
        plots::error_vs_tilt(&dir.join(files::ERROR_VS_TILT_PNG), &scenes, &plan, &runs)?;
        plots::error_cdf(&dir.join(files::ERROR_CDF_PNG), &scenes, &plan, &runs)?;
    }
    if !args.quiet {
        eprintln!(
            "eval: {} scenes x {} configurations = {} runs in {wall_s:.1} s on {} threads",
            scenes.len(),
            plan.configs().len(),
            runs.len(),
            rayon::current_num_threads()
        );
    }
    Ok(())
}
