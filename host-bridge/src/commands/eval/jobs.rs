//! The scenes, the configurations (mode x voxel size) and the run over both, in parallel.
//!
//! Every scene is read once and run with every configuration; scenes and configurations are
//! spread over rayon's pool (`RAYON_NUM_THREADS` threads, default one per core). The runs come
//! back in a fixed order (scene name, then mode, then voxel size, as given), so everything but
//! the timings is the same whatever the number of threads.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use mouthpose_kernel::estimate::Model;
use mouthpose_kernel::fit::quadric::FitMetrics;
use mouthpose_kernel::pipeline::{validate_config, Config};
use mouthpose_kernel::{Mode, MouthState, StatePolicy};
use rayon::prelude::*;

use super::EvalArgs;
use crate::commands::options::{AnchorArg, KernelArgs, ModeArg, StateArg};
use crate::input::{InputSpec, Prefer, SCENE_TRUTH};
use crate::run::{self, Timing};
use crate::truth::{self, Errors, Truth};

/// One scene directory and its truth.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Directory name (the scene's name in every table and CSV).
    pub name: String,
    /// The directory.
    pub dir: PathBuf,
    /// Its `truth.json`.
    pub truth: Truth,
}

/// The scene directories directly under `dir` that hold a `truth.json`, sorted by name, with
/// their truth read. A truth file that cannot be read or parsed is an error (naming it).
pub fn discover(dir: &Path) -> anyhow::Result<Vec<Scene>> {
    let mut dirs = Vec::new();
    for entry in
        std::fs::read_dir(dir).with_context(|| format!("{}: cannot list", dir.display()))?
    {
        let p = entry
            .with_context(|| format!("{}: cannot list", dir.display()))?
            .path();
        if p.is_dir() && p.join(SCENE_TRUTH).is_file() {
            dirs.push(p);
        }
    }
    dirs.sort();
    if dirs.is_empty() {
        bail!(
            "{}: no scene directories with {SCENE_TRUTH} in it",
            dir.display()
        );
    }
    dirs.into_iter()
        .map(|d| {
            let truth = Truth::read(&d.join(SCENE_TRUTH))?;
            let name = d
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            Ok(Scene {
                name,
                dir: d,
                truth,
            })
        })
        .collect()
}

/// One configuration: a mode and a voxel size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunConfig {
    /// Index into [`Plan::modes`].
    pub mode: usize,
    /// Index into [`Plan::voxels_mm`].
    pub voxel: usize,
}

/// What to run: modes x voxel sizes, the state policy and the grid settings.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Modes, in the order given (duplicates removed).
    pub modes: Vec<Mode>,
    /// Voxel edges, mm (0 = none), in the order given (duplicates removed).
    pub voxels_mm: Vec<f32>,
    /// Each scene's true state as the given state.
    pub given_state: bool,
    /// The state policy when not `given_state`.
    pub state: StateArg,
    /// Grid anchoring.
    pub anchor: AnchorArg,
    /// Grid capacity, cells.
    pub capacity: Option<usize>,
    /// Depth frame or cloud.
    pub prefer: Prefer,
    /// Leave out the skin ring (`--no-skin`).
    pub no_skin: bool,
}

fn mode_of(m: ModeArg) -> Mode {
    match m {
        ModeArg::Robust => Mode::Robust,
        ModeArg::Paper => Mode::Paper,
    }
}

fn mode_arg(m: Mode) -> ModeArg {
    match m {
        Mode::Robust => ModeArg::Robust,
        Mode::Paper => ModeArg::Paper,
    }
}

/// `1 mm`, `2.5 mm`, `none`.
pub fn voxel_label(voxel_mm: f32) -> String {
    if voxel_mm == 0.0 {
        "none".to_owned()
    } else {
        format!("{voxel_mm} mm")
    }
}

impl Plan {
    /// The plan of the command line; a voxel size the kernel rejects is an error.
    pub fn from_args(args: &EvalArgs) -> anyhow::Result<Plan> {
        let mut modes = Vec::new();
        for m in args.modes.iter().copied().map(mode_of) {
            if !modes.contains(&m) {
                modes.push(m);
            }
        }
        let mut voxels_mm: Vec<f32> = Vec::new();
        for &v in &args.voxels_mm {
            if !voxels_mm.iter().any(|w| w.to_bits() == v.to_bits()) {
                voxels_mm.push(v);
            }
        }
        if modes.is_empty() || voxels_mm.is_empty() {
            bail!("--modes and --voxels must each name at least one value");
        }
        let plan = Plan {
            modes,
            voxels_mm,
            given_state: args.given_state,
            state: args.state,
            anchor: args.anchor,
            capacity: args.capacity,
            prefer: args.prefer,
            no_skin: args.no_skin,
        };
        for &v in &plan.voxels_mm {
            validate_config(&plan.kernel(Mode::Robust, v).config())
                .map_err(|e| anyhow::anyhow!("--voxels {v}: {e}"))?;
        }
        Ok(plan)
    }

    /// The kernel arguments of one configuration.
    pub fn kernel(&self, mode: Mode, voxel_mm: f32) -> KernelArgs {
        KernelArgs {
            mode: mode_arg(mode),
            state: self.state,
            voxel_mm,
            anchor: self.anchor,
            capacity: self.capacity,
            prefer: self.prefer,
            no_skin: self.no_skin,
        }
    }

    /// Every configuration, mode-major: index `mode * voxels + voxel`.
    pub fn configs(&self) -> Vec<RunConfig> {
        (0..self.modes.len())
            .flat_map(|mode| (0..self.voxels_mm.len()).map(move |voxel| RunConfig { mode, voxel }))
            .collect()
    }

    /// Index of a configuration in [`Plan::configs`].
    pub fn config_index(&self, mode: usize, voxel: usize) -> usize {
        mode * self.voxels_mm.len() + voxel
    }

    /// The kernel configuration of `c` for a scene whose truth is `truth`.
    pub fn config_for(&self, c: RunConfig, truth: &Truth) -> Config {
        let config = self
            .kernel(self.modes[c.mode], self.voxels_mm[c.voxel])
            .config();
        if self.given_state {
            Config {
                state: StatePolicy::Given(truth.kernel_state()),
                ..config
            }
        } else {
            config
        }
    }

    /// `given (each scene's true state)`, `auto`, `closed`, ...
    pub fn state_label(&self) -> &'static str {
        if self.given_state {
            return "given (each scene's true state)";
        }
        match self.state {
            StateArg::Auto => "auto (classified)",
            StateArg::Closed => "closed for every scene",
            StateArg::HalfOpen => "half-open for every scene",
            StateArg::Open => "open for every scene",
        }
    }
}

/// A successful run's measures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fitted {
    /// Errors against the truth.
    pub errors: Errors,
    /// State the estimate used.
    pub state: MouthState,
    /// Quality score (0-1).
    pub quality_score: f32,
    /// Below the low-quality threshold.
    pub low_quality: bool,
    /// The quadric's RMSE / MAE / R² when the model is a quadric surface (closed mouth).
    pub quadric: Option<FitMetrics>,
}

/// A failed run: the kernel's typed error.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failed {
    /// `Error::kind()`, e.g. `degenerate`.
    pub kind: &'static str,
    /// The error's message.
    pub message: String,
}

/// One scene x configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// The estimate's measures, or the failure.
    pub result: Result<Fitted, Failed>,
    /// Kernel wall-clock time (also for a failure: the time it took to fail).
    pub timing: Timing,
    /// CPU time of the thread over the same call, µs (`None` where the platform has no
    /// thread CPU clock). Unlike `timing`, it does not grow when other processes take the
    /// cores.
    pub cpu_us: Option<f64>,
}

impl Run {
    /// The angle error, deg; `+inf` for a failure.
    pub fn angle_or_inf(&self) -> f64 {
        match &self.result {
            Ok(f) => f64::from(f.errors.angle_deg),
            Err(_) => f64::INFINITY,
        }
    }
}

/// CPU time this thread has used, µs (`CLOCK_THREAD_CPUTIME_ID`).
#[cfg(unix)]
fn thread_cpu_us() -> Option<f64> {
    let mut ts = nix::libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec that outlives the call; clock_gettime writes
    // only it.
    let r = unsafe { nix::libc::clock_gettime(nix::libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    (r == 0).then(|| ts.tv_sec as f64 * 1e6 + ts.tv_nsec as f64 / 1e3)
}

/// No thread CPU clock here.
#[cfg(not(unix))]
fn thread_cpu_us() -> Option<f64> {
    None
}

fn run_one(input: &crate::input::Input, config: &Config, plan: &Plan, truth: &Truth) -> Run {
    // The call holds no rayon join point, so this thread runs nothing else meanwhile.
    let cpu0 = thread_cpu_us();
    let skin = (!plan.no_skin).then_some(crate::skin_ring::DEFAULT_RING);
    let (result, timing) = run::estimate(input, config, plan.capacity, skin);
    let cpu_us = cpu0.zip(thread_cpu_us()).map(|(a, b)| b - a);
    let result = match result {
        Ok(e) => Ok(Fitted {
            errors: truth::errors(&e, truth),
            state: e.state,
            quality_score: e.quality.score,
            low_quality: e.quality.is_low(),
            quadric: match e.model {
                Model::Quadric(_) => Some(e.fit),
                _ => None,
            },
        }),
        Err(err) => Err(Failed {
            kind: err.kind(),
            message: err.to_string(),
        }),
    };
    Run {
        result,
        timing,
        cpu_us,
    }
}

fn progress_bar(total: u64, show: bool) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    // The stderr target hides itself when stderr is not a terminal.
    let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
    if let Ok(style) =
        ProgressStyle::with_template("eval {bar:40} {pos}/{len} runs, {elapsed} (eta {eta})")
    {
        bar.set_style(style);
    }
    bar
}

/// Runs every scene with every configuration of `plan`: `runs[scene * configs + config]`.
/// A scene whose input cannot be read is an error (naming it), not a failure of the kernel.
pub fn evaluate(scenes: &[Scene], plan: &Plan, progress: bool) -> anyhow::Result<Vec<Run>> {
    let configs = plan.configs();
    let bar = progress_bar((scenes.len() * configs.len()) as u64, progress);
    let per_scene: anyhow::Result<Vec<Vec<Run>>> = scenes
        .par_iter()
        .map(|scene| {
            let input = InputSpec::resolve(&scene.dir, plan.prefer)
                .and_then(|s| s.load())
                .with_context(|| format!("scene {}", scene.name))?;
            Ok(configs
                .par_iter()
                .map(|&c| {
                    let run = run_one(
                        &input,
                        &plan.config_for(c, &scene.truth),
                        plan,
                        &scene.truth,
                    );
                    bar.inc(1);
                    run
                })
                .collect())
        })
        .collect();
    bar.finish_and_clear();
    Ok(per_scene?.into_iter().flatten().collect())
}
