//! `mouthpose fit`: the kernel in-process on each input; a readable summary or NDJSON.

use std::io::Write;

use anyhow::bail;

use super::options::{InputArgs, KernelArgs};
use crate::input::{InputSpec, SCENE_TRUTH};
use crate::report;
use crate::run;
use crate::truth::{self, Truth};

/// `mouthpose fit` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct FitArgs {
    #[command(flatten)]
    /// Inputs.
    pub input: InputArgs,
    #[command(flatten)]
    /// Kernel configuration.
    pub kernel: KernelArgs,
    /// One JSON object per input (NDJSON) instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Write the cloud (red), the skin ring around the mask (cyan; depth frames, robust mode),
    /// the traced contour (magenta), the fitted model (blue) and the posture arrow (green) as a
    /// coloured PLY; with several inputs, `-N` is added before the extension.
    #[arg(long, value_name = "OUT.ply")]
    pub export_ply: Option<std::path::PathBuf>,
    /// Draw each input as a PNG: the cloud (red), the skin ring (cyan; depth frames, robust
    /// mode), the fitted quadric, ellipse or circle (blue),
    /// the traced contour (magenta), the posture arrow (green) and, for a scene with a
    /// truth.json, the true normal and contour (grey), in a 3-D, a front and a side view; a
    /// failed input gets its cloud and the error. PATH ending in `/` (or an existing
    /// directory): one `PATH/<scene or file name>.png` per input; otherwise PATH itself for one
    /// input and `-N` before the extension for several (like --export-ply). Needs a TrueType
    /// font (Debian: fonts-dejavu-core; or MOUTHPOSE_FONT=FILE.ttf).
    #[arg(long, value_name = "PATH")]
    pub figure: Option<std::path::PathBuf>,
}

/// What a run came to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    /// Inputs estimated.
    pub ok: usize,
    /// Inputs reported as failed.
    pub failed: usize,
}

/// Collects the input specs: explicit depth frame first, then positional inputs. A positional
/// input that cannot be resolved is returned as an error entry, so it is reported, not dropped.
pub fn specs(
    args: &InputArgs,
    prefer: crate::input::Prefer,
) -> anyhow::Result<Vec<(String, anyhow::Result<InputSpec>)>> {
    let mut out = Vec::new();
    if let (Some(d), Some(m), Some(k)) = (&args.depth, &args.mask, &args.intrinsics) {
        let spec = InputSpec::Depth {
            depth: d.clone(),
            mask: m.clone(),
            intrinsics: k.clone(),
        };
        out.push((spec.name(), Ok(spec)));
    }
    for p in &args.inputs {
        out.push((p.display().to_string(), InputSpec::resolve(p, prefer)));
    }
    if out.is_empty() {
        bail!("no input: give PLY files or scene directories, or --depth D.png --mask M.png --intrinsics I.json");
    }
    Ok(out)
}

/// Runs `fit`, writing to `out`.
pub fn run(args: &FitArgs, out: &mut dyn Write) -> anyhow::Result<Outcome> {
    let config = args.kernel.config();
    mouthpose_kernel::pipeline::validate_config(&config)
        .map_err(|e| anyhow::anyhow!("--voxel {}: {e}", args.kernel.voxel_mm))?;
    let mut outcome = Outcome { ok: 0, failed: 0 };
    let specs = specs(&args.input, args.kernel.prefer)?;
    let many = specs.len() > 1;
    let mut figures = match &args.figure {
        Some(p) => {
            crate::figure::check_font()?;
            Some(crate::figure::FigurePaths::new(p, specs.len()))
        }
        None => None,
    };
    for (index, (name, spec)) in specs.into_iter().enumerate() {
        let loaded = spec.and_then(|s| Ok((s.load()?, s)));
        let (input, spec) = match loaded {
            Ok(x) => x,
            Err(e) => {
                outcome.failed += 1;
                let msg = format!("{e:#}");
                if let Some(paths) = &mut figures {
                    let fail = crate::figure::Outcome::Failed {
                        kind: "input",
                        message: &msg,
                    };
                    figure(
                        paths.path_for(index, &name),
                        &name,
                        &[],
                        &[],
                        &[],
                        fail,
                        None,
                    )?;
                }
                if args.json {
                    writeln!(out, "{}", report::error_json(&name, "input", &msg))?;
                } else {
                    writeln!(out, "{name}: FAILED (input): {msg}")?;
                }
                continue;
            }
        };
        let name = spec.name();
        let mut contour = Vec::new();
        let (result, timing) = run::estimate_traced(
            &input,
            &config,
            args.kernel.capacity,
            args.kernel.skin(),
            Some(&mut contour),
        );
        let truth = spec.scene_dir().and_then(scene_truth);
        // The cloud and the skin ring as drawn and exported: worked out once, and only when
        // a figure or an export wants them.
        let exported = result.is_ok() && args.export_ply.is_some();
        let (cloud, skin) = if figures.is_some() || exported {
            (
                run::points_of(&input, &config),
                run::skin_points_of(&input, &config, args.kernel.skin()),
            )
        } else {
            (Vec::new(), Vec::new())
        };
        if let Some(paths) = &mut figures {
            let message = result
                .as_ref()
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            let fig = match &result {
                Ok(e) => crate::figure::Outcome::Estimated(e),
                Err(e) => crate::figure::Outcome::Failed {
                    kind: e.kind(),
                    message: &message,
                },
            };
            let path = paths.path_for(index, &name);
            figure(path, &name, &cloud, &skin, &contour, fig, truth.as_ref())?;
        }
        match result {
            Ok(e) => {
                outcome.ok += 1;
                if let Some(path) = &args.export_ply {
                    let path = if many {
                        numbered(path, index)
                    } else {
                        path.clone()
                    };
                    crate::export::write(&path, &cloud, &skin, &e, &contour)?;
                }
                let truth = truth.as_ref().map(|t| truth::errors(&e, t));
                if args.json {
                    writeln!(
                        out,
                        "{}",
                        report::estimate_json(&name, &e, &timing, truth.as_ref())
                    )?;
                } else {
                    write!(
                        out,
                        "{}",
                        report::estimate_text(&name, &e, &timing, truth.as_ref())
                    )?;
                }
            }
            Err(e) => {
                outcome.failed += 1;
                if args.json {
                    writeln!(out, "{}", report::kernel_error_json(&name, &e))?;
                } else {
                    writeln!(out, "{name}: FAILED ({}): {e}", e.kind())?;
                }
            }
        }
    }
    Ok(outcome)
}

/// `--figure`: draws one input's figure to `path`.
fn figure(
    path: std::path::PathBuf,
    name: &str,
    cloud_mm: &[[f32; 3]],
    skin_mm: &[[f32; 3]],
    contour_mm: &[[f32; 3]],
    outcome: crate::figure::Outcome<'_>,
    truth: Option<&Truth>,
) -> anyhow::Result<()> {
    let truth = truth.map(crate::figure::TruthOverlay::of);
    let fig = crate::figure::FitFigure {
        name,
        cloud_mm,
        skin_mm,
        contour_mm,
        outcome,
        truth: truth.as_ref(),
    };
    crate::figure::write_fit(&path, &fig)
}

/// `out.ply` -> `out-3.ply`.
fn numbered(path: &std::path::Path, index: usize) -> std::path::PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    path.with_file_name(format!("{stem}-{index}{ext}"))
}

/// A scene directory's truth, if it has one. A truth file that exists but cannot be read is
/// said on stderr (the estimate itself does not need it, so the input still runs).
fn scene_truth(dir: &std::path::Path) -> Option<Truth> {
    let path = dir.join(SCENE_TRUTH);
    if !path.exists() {
        return None;
    }
    match Truth::read(&path) {
        Ok(t) => Some(t),
        Err(e) => {
            eprintln!("mouthpose: warning: {e:#} (no error against the truth for this input)");
            None
        }
    }
}
