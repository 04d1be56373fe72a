//! `mouthpose stream`: the same inputs, options and output as `fit`, estimated on the device
//! over a serial link (`link`).
//!
//! Depth frames go as `DepthRowsChunk`s (masked pixels only, run-length and delta coded): the
//! device's estimate is exactly `fit --capacity 4096`'s. PLY clouds go as `PointChunk`s in
//! 0.01 mm fixed point, so the device sees points up to 0.005 mm from the file's (non-finite
//! points are not sent): its estimate is exactly `fit`'s on those rounded points, and close to
//! `fit`'s on the file (same state, normals a fraction of a degree apart). Each JSON line is `fit`'s, with
//! `timing_us` measured at the host (`voxel`: writing the frame, while the device accumulates
//! it; `fit`: from the last byte written to the `Result`; `total`: the round trip) and a
//! `link` object: `bytes_sent`, `bytes_received` (everything for this input, retries and a
//! `Configure` included), `round_trip_ms`, `retries`, `skin_pixels` (the skin ring's pixels
//! sent with a depth frame; `--no-skin` sends none) and `bytes_per_masked_pixel` (wire bytes of
//! one send of the frame per pixel or point it carries, masked and ring pixels alike).
//!
//! A failed input is reported (`ok: false`, `error.kind`, `error.message`), never dropped. If
//! the link itself fails (the port closes, or the device stops answering even a `Ping`), the
//! remaining inputs are reported as not sent and the command exits with status 1.
//!
//! # Link figures
//! At the end, one `stream: link: ...` line on stderr (and `--link-stats FILE`, JSON) says what
//! the run cost the link ([`RunFigures`]): inputs sent, answered, lost (each with its reason,
//! the error's kind and message, also on its own output line), retried, the faults the link
//! detected by kind, and the times the device had to be configured again after a reset. With
//! `--verify` every answer is also checked against the kernel run in-process on the input as
//! the device received it (`fit --capacity` the device's grid, clouds in 0.01 mm fixed point):
//! an answer that differs is counted as `undetected` (a corrupted result that got through) and
//! makes the command fail (status 1). `mouthpose relay` counts the faults it injected.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context};
use mouthpose_kernel::pipeline::Config;
use mouthpose_kernel::wire::{bytes_per_masked_pixel, point_from_wire, point_to_wire};
use mouthpose_kernel::{Error, Estimate};
use serde_json::{json, Value};

use super::fit::{self, Outcome};
use super::options::{InputArgs, KernelArgs};
use crate::input::{Input, SCENE_TRUTH};
use crate::link::{self, FrameData, FrameReport, Link, LinkError, LinkOptions, LinkStats, Traffic};
use crate::report;
use crate::run::{self, Timing};
use crate::skin_ring::RingSpec;
use crate::truth::{self, Truth};

/// Serial link options.
#[derive(Debug, Clone, clap::Args)]
pub struct LinkArgs {
    /// Serial port of the device (`mouthpose ports` lists them), or device-sim's pty.
    #[arg(long, value_name = "PATH")]
    pub port: String,
    /// Baud rate (8N1).
    #[arg(long, value_name = "N", default_value_t = link::DEFAULT_BAUD)]
    pub baud: u32,
    /// Longest wait for each answer, ms (a frame's own time on the wire is added).
    #[arg(long, value_name = "T", default_value_t = link::DEFAULT_TIMEOUT_MS)]
    pub timeout_ms: u64,
    /// Times an exchange is sent again after a timeout or a damaged or dropped frame.
    #[arg(long, value_name = "R", default_value_t = link::DEFAULT_RETRIES)]
    pub retries: u32,
}

impl LinkArgs {
    /// The link's options.
    pub fn options(&self) -> LinkOptions {
        LinkOptions {
            timeout: std::time::Duration::from_millis(self.timeout_ms),
            retries: self.retries,
            baud: self.baud,
        }
    }
}

/// `mouthpose stream` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct StreamArgs {
    #[command(flatten)]
    /// Inputs.
    pub input: InputArgs,
    #[command(flatten)]
    /// Kernel configuration.
    pub kernel: KernelArgs,
    #[command(flatten)]
    /// The serial link.
    pub link: LinkArgs,
    /// One JSON object per input (NDJSON) instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Write the run's link figures here as JSON (sent, answered, lost with reasons, retried,
    /// faults detected by kind, reconnects; with --verify, undetected).
    #[arg(long, value_name = "FILE")]
    pub link_stats: Option<PathBuf>,
    /// Check every answer against the kernel run in-process on the input as the device got it;
    /// an answer that differs counts as undetected corruption (the command then fails).
    #[arg(long)]
    pub verify: bool,
}

/// Normals of the device's and the in-process estimate may differ by this much per component
/// (`--verify`): the firmware's f32 arithmetic on the M4F may round differently.
pub const VERIFY_NORMAL_TOL: f32 = 1e-3;
/// Centres may differ by this much per component, mm (`--verify`).
pub const VERIFY_CENTRE_TOL_MM: f32 = 1e-2;

/// One lost input: what it was and why.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Lost {
    /// The input's name.
    pub input: String,
    /// `error.kind` (`timeout`, `link_failed`, ...).
    pub kind: String,
    /// `error.message`: the exchange, the attempts and the last fault.
    pub reason: String,
}

/// What one `stream` run cost the link: the host's half of the fault figures.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RunFigures {
    /// Inputs given to the link (loaded, not skipped after a fatal link failure).
    pub sent: u64,
    /// Inputs the device answered (an estimate or the kernel's typed error).
    pub answered: u64,
    /// Inputs given up after the last attempt, each with its reason.
    pub lost: u64,
    /// [`RunFigures::lost`], by error kind.
    pub lost_by: BTreeMap<String, u64>,
    /// The lost inputs.
    pub lost_inputs: Vec<Lost>,
    /// Inputs not sent because the link had failed for good.
    pub not_sent: u64,
    /// The link's own counts (frames, retries, faults detected by kind, reconnects).
    pub link: LinkStats,
    /// Answers checked against the in-process kernel (`--verify`).
    pub verified: u64,
    /// ... of which bit for bit the same.
    pub verified_exact: u64,
    /// Answers that differ from the in-process kernel's: corruption that got through.
    pub undetected: u64,
}

impl RunFigures {
    /// The one-line summary.
    pub fn line(&self) -> String {
        let by = |m: &BTreeMap<String, u64>| {
            if m.is_empty() {
                String::new()
            } else {
                let parts: Vec<String> = m.iter().map(|(k, v)| format!("{k} {v}")).collect();
                format!(" ({})", parts.join(", "))
            }
        };
        let verify = if self.verified > 0 || self.undetected > 0 {
            format!(
                "; verified {} ({} bit for bit), undetected {}",
                self.verified, self.verified_exact, self.undetected
            )
        } else {
            String::new()
        };
        format!(
            "{} sent, {} answered, {} lost{}, {} not sent; {} retried ({} retries); {} faults detected{}; {} reconnects{verify}",
            self.sent,
            self.answered,
            self.lost,
            by(&self.lost_by),
            self.not_sent,
            self.link.retried,
            self.link.retries,
            self.link.detected,
            by(&self.link.detected_by),
            self.link.reconnects,
        )
    }
}

/// How a device answer compares with the in-process one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Agreement {
    /// Bit for bit.
    Exact,
    /// Same state, mode, model kind, point counts and error; normal and centre within
    /// [`VERIFY_NORMAL_TOL`] and [`VERIFY_CENTRE_TOL_MM`].
    Within,
    /// Anything else.
    Differs,
}

/// Compares the device's outcome with the in-process kernel's.
pub fn agreement(device: &Result<Estimate, Error>, local: &Result<Estimate, Error>) -> Agreement {
    if device == local {
        return Agreement::Exact;
    }
    let (Ok(d), Ok(l)) = (device, local) else {
        return Agreement::Differs;
    };
    let close = |a: [f32; 3], b: [f32; 3], tol: f32| (0..3).all(|i| (a[i] - b[i]).abs() <= tol);
    let same = d.state == l.state
        && d.state_source == l.state_source
        && d.mode == l.mode
        && d.points == l.points
        && std::mem::discriminant(&d.model) == std::mem::discriminant(&l.model)
        && close(d.pose.normal, l.pose.normal, VERIFY_NORMAL_TOL)
        && close(d.pose.centre_mm, l.pose.centre_mm, VERIFY_CENTRE_TOL_MM);
    if same {
        Agreement::Within
    } else {
        Agreement::Differs
    }
}

/// Runs `stream`, writing to `out`. `Err` when the link cannot be opened or failed for good
/// (after every input has been reported).
pub fn run(args: &StreamArgs, out: &mut dyn Write) -> anyhow::Result<Outcome> {
    let config = args.kernel.config();
    mouthpose_kernel::pipeline::validate_config(&config)
        .map_err(|e| anyhow::anyhow!("--voxel {}: {e}", args.kernel.voxel_mm))?;
    let specs = fit::specs(&args.input, args.kernel.prefer)?;
    let port = link::open(&args.link.port, args.link.baud)?;
    let mut link = Link::connect(port, args.link.options())?;
    let info = link.info().clone();
    if let Some(c) = args.kernel.capacity {
        if u32::try_from(c).ok() != Some(info.capacities.voxel_cells) {
            bail!(
                "--capacity {c}: the device's grid has {} cells and cannot be changed",
                info.capacities.voxel_cells
            );
        }
    }
    if !args.json {
        writeln!(
            out,
            "device: {} firmware {}.{}.{}, {} voxel cells, on {}",
            info.board,
            info.firmware.major,
            info.firmware.minor,
            info.firmware.patch,
            info.capacities.voxel_cells,
            args.link.port
        )?;
    }
    let mut outcome = Outcome { ok: 0, failed: 0 };
    let mut fatal: Option<LinkError> = None;
    let mut figures = RunFigures::default();
    let cells = usize::try_from(info.capacities.voxel_cells).unwrap_or(usize::MAX);
    for (name, spec) in specs {
        if let Some(f) = &fatal {
            figures.not_sent += 1;
            outcome.failed += 1;
            let msg = format!("not sent: the link failed on an earlier input ({f})");
            let name = spec.as_ref().map_or(name, |s| s.name());
            print_error(out, args.json, &name, "not_sent", &msg, None)?;
            continue;
        }
        let (input, spec) = match spec.and_then(|s| Ok((s.load()?, s))) {
            Ok(x) => x,
            Err(e) => {
                // Named as fit names it.
                outcome.failed += 1;
                print_error(out, args.json, &name, "input", &format!("{e:#}"), None)?;
                continue;
            }
        };
        let name = spec.name();
        let before = link.traffic();
        let as_sent = as_sent(&input);
        figures.sent += 1;
        let sent = stream_one(&mut link, &name, &as_sent, &config, args.kernel.skin());
        let traffic = link.traffic().since(before);
        let report = match sent {
            Ok(r) => {
                figures.answered += 1;
                if args.verify {
                    let (local, _) =
                        run::estimate(&as_sent, &config, Some(cells), args.kernel.skin());
                    figures.verified += 1;
                    match agreement(&r.outcome, &local) {
                        Agreement::Exact => figures.verified_exact += 1,
                        Agreement::Within => {}
                        Agreement::Differs => {
                            figures.undetected += 1;
                            eprintln!(
                                "stream: {name}: UNDETECTED: the device's answer differs from the in-process kernel's\n  device {:?}\n  kernel {:?}",
                                r.outcome, local
                            );
                        }
                    }
                }
                r
            }
            Err(e) => {
                outcome.failed += 1;
                if !matches!(e, LinkError::ConfigRejected(_) | LinkError::Encode(_)) {
                    figures.lost += 1;
                    *figures.lost_by.entry(e.kind().to_string()).or_default() += 1;
                    figures.lost_inputs.push(Lost {
                        input: name.clone(),
                        kind: e.kind().to_string(),
                        reason: e.to_string(),
                    });
                }
                // After a timeout, a Ping tells a device that stopped from one frame that got lost.
                let lost = e.is_fatal() || (e.kind() == "timeout" && link.ping().is_err());
                print_error(
                    out,
                    args.json,
                    &name,
                    e.kind(),
                    &e.to_string(),
                    Some(&traffic),
                )?;
                if lost {
                    fatal = Some(e);
                }
                continue;
            }
        };
        let link_json = link_json(&report, &traffic);
        match &report.outcome {
            Ok(e) => {
                outcome.ok += 1;
                let timing = timing(&report);
                let truth = spec
                    .scene_dir()
                    .and_then(|d| Truth::read(&d.join(SCENE_TRUTH)).ok())
                    .map(|t| truth::errors(e, &t));
                if args.json {
                    let mut v = report::estimate_json(&name, e, &timing, truth.as_ref());
                    v["link"] = link_json;
                    writeln!(out, "{v}")?;
                } else {
                    let text = report::estimate_text(&name, e, &timing, truth.as_ref())
                        .replace(" ms in the kernel", " ms round trip to the device");
                    write!(out, "{text}")?;
                    writeln!(out, "  link     {}", link_text(&report, &traffic))?;
                }
            }
            Err(e) => {
                outcome.failed += 1;
                if args.json {
                    let mut v = report::kernel_error_json(&name, e);
                    v["link"] = link_json;
                    writeln!(out, "{v}")?;
                } else {
                    writeln!(out, "{name}: FAILED ({}): {e}", e.kind())?;
                }
            }
        }
    }
    figures.link = link.stats().clone();
    eprintln!("stream: link: {}", figures.line());
    if let Some(path) = &args.link_stats {
        let v = serde_json::to_value(&figures)?;
        std::fs::write(path, format!("{v:#}\n"))
            .with_context(|| format!("--link-stats {}", path.display()))?;
    }
    if figures.undetected > 0 && fatal.is_none() {
        bail!(
            "--verify: {} of {} answers differ from the in-process kernel's",
            figures.undetected,
            figures.verified
        );
    }
    match fatal {
        Some(e) => Err(anyhow::Error::new(e).context(format!(
            "the link failed; {} of {} inputs estimated",
            outcome.ok,
            outcome.ok + outcome.failed
        ))),
        None => Ok(outcome),
    }
}

/// The input as the device receives it: clouds in 0.01 mm fixed point, non-finite points
/// left out (they cannot be sent); depth frames as they are.
fn as_sent(input: &Input) -> Cow<'_, Input> {
    match input {
        Input::Cloud(points) => Cow::Owned(Input::Cloud(
            points
                .iter()
                .filter_map(|p| point_to_wire(*p).ok().map(point_from_wire))
                .collect(),
        )),
        Input::Depth { .. } => Cow::Borrowed(input),
    }
}

/// Configures the device for `input` (if it is not already) and sends it, a depth frame with
/// the skin ring `skin`; `input` is as sent ([`as_sent`]), so that Open3D anchoring uses the
/// device's own minimum bound.
fn stream_one<T: link::Transport>(
    link: &mut Link<T>,
    name: &str,
    input: &Input,
    config: &Config,
    skin: Option<RingSpec>,
) -> Result<FrameReport, LinkError> {
    match input {
        Input::Cloud(sendable) => {
            let config = run::resolve_anchor(config, input);
            // Point frames do not use the intrinsics: keep whatever the device has.
            let k = link.setup().map_or(link::POINTS_INTRINSICS, |(k, _)| k);
            link.configure(k, config)?;
            link.frame(name, FrameData::Points(sendable))
        }
        Input::Depth {
            depth,
            mask,
            intrinsics,
        } => {
            link.configure(*intrinsics, run::resolve_anchor(config, input))?;
            let width = u16::try_from(depth.width)
                .map_err(|_| LinkError::Encode(mouthpose_kernel::wire::WireError::ImageShape))?;
            // The paper mode does not use the ring: not sent.
            let ring = skin
                .filter(|_| config.mode == mouthpose_kernel::Mode::Robust)
                .map(|spec| crate::skin_ring::ring_mask(depth, mask, intrinsics, spec));
            link.frame(
                name,
                FrameData::DepthRows {
                    width,
                    depth: &depth.data,
                    mask: &mask.data,
                    skin: ring.as_deref(),
                },
            )
        }
    }
}

/// The host's view of the time: the frame's write, the wait for the answer, the round trip.
fn timing(r: &FrameReport) -> Timing {
    let us = |d: std::time::Duration| d.as_secs_f64() * 1e6;
    Timing {
        voxel_us: us(r.send),
        fit_us: us(r.wait),
        total: us(r.round_trip),
    }
}

fn link_json(r: &FrameReport, t: &Traffic) -> Value {
    let ms = (r.round_trip.as_secs_f64() * 1e6).round() / 1e3;
    json!({
        "bytes_sent": t.bytes_sent,
        "bytes_received": t.bytes_received,
        "round_trip_ms": ms,
        "retries": r.retries,
        "skin_pixels": r.wire.skin_pixels,
        "bytes_per_masked_pixel": bytes_per_pixel(r)
            .map(|b| (f64::from(b) * 1000.0).round() / 1000.0),
    })
}

/// Wire bytes of one send of the frame per pixel (or point) it carries, the skin ring's
/// pixels included.
fn bytes_per_pixel(r: &FrameReport) -> Option<f32> {
    bytes_per_masked_pixel(
        r.wire.wire_bytes,
        r.wire.points.saturating_add(r.wire.skin_pixels),
    )
}

fn link_text(r: &FrameReport, t: &Traffic) -> String {
    let per = bytes_per_pixel(r).map_or_else(|| "-".to_string(), |b| format!("{b:.2}"));
    format!(
        "{} B sent, {} B received, {} chunks, {} skin-ring pixels, {per} B per pixel, {:.2} ms round trip, {} retries",
        t.bytes_sent,
        t.bytes_received,
        r.wire.chunks,
        r.wire.skin_pixels,
        r.round_trip.as_secs_f64() * 1e3,
        r.retries
    )
}

fn print_error(
    out: &mut dyn Write,
    json: bool,
    name: &str,
    kind: &str,
    msg: &str,
    traffic: Option<&Traffic>,
) -> std::io::Result<()> {
    if json {
        let mut v = report::error_json(name, kind, msg);
        if let Some(t) = traffic {
            v["link"] = json!({"bytes_sent": t.bytes_sent, "bytes_received": t.bytes_received});
        }
        writeln!(out, "{v}")
    } else {
        writeln!(out, "{name}: FAILED ({kind}): {msg}")
    }
}
