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
    /// Write the cloud (red), traced contour and fitted model (blue) and posture arrow (green)
    /// as a coloured PLY; with several inputs, `-N` is added before the extension.
    #[arg(long, value_name = "OUT.ply")]
    pub export_ply: Option<std::path::PathBuf>,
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
    for (index, (name, spec)) in specs.into_iter().enumerate() {
        let loaded = spec.and_then(|s| Ok((s.load()?, s)));
        let (input, spec) = match loaded {
            Ok(x) => x,
            Err(e) => {
                outcome.failed += 1;
                let msg = format!("{e:#}");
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
        let (result, timing) =
            run::estimate_traced(&input, &config, args.kernel.capacity, Some(&mut contour));
        match result {
            Ok(e) => {
                outcome.ok += 1;
                if let Some(path) = &args.export_ply {
                    let path = if many {
                        numbered(path, index)
                    } else {
                        path.clone()
                    };
                    crate::export::write(&path, &run::points_of(&input, &config), &e, &contour)?;
                }
                let truth = spec
                    .scene_dir()
                    .and_then(|d| Truth::read(&d.join(SCENE_TRUTH)).ok())
                    .map(|t| truth::errors(&e, &t));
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
