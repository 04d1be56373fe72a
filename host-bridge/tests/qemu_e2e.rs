//! End to end under QEMU: the STM32F405 firmware (`firmware-example/`, the kernel's `Service`
//! on USART1) boots on QEMU's `netduinoplus2` in `serve` mode with its UART on a pty, and
//! `mouthpose stream` sends it synthetic scenes of every state (closed, half-open, open; clean
//! and with a spoon), as depth frames and as clouds. The device's answers must be the
//! in-process kernel's (`mouthpose fit --json --capacity 4096`, same options): the same state,
//! normals within 1e-3, centres within 0.01 mm, the same point counts, the same errors.
//!
//! Clouds are compared with `fit` on the cloud as the device receives it: `stream` sends
//! points in 0.01 mm fixed point (`wire::point_to_wire`, non-finite points dropped), and the
//! robust pipeline's discrete choices (RANSAC inliers, contour cells) can differ on points
//! moved by 0.005 mm, so `fit` on the original `cloud.ply` is only printed next to it.
//!
//! # Running it
//! The test needs `qemu-system-arm` (Debian: `apt-get install -y qemu-system-arm`),
//! `defmt-print` (`cargo install defmt-print --locked`; on `PATH`, in `~/.cargo/bin`, or
//! `DEFMT_PRINT`), `timeout` and `stdbuf` (coreutils), and the firmware ELF. It runs with
//! every other test (`cargo test --workspace`); `./ci.sh setup` installs the tools, and
//! `scripts/qemu-e2e.sh` runs it alone:
//!
//! ```sh
//! cargo test --release -p mouthpose --test qemu_e2e -- --nocapture
//! ```
//!
//! When it runs, anything missing is a loud failure with the command that installs it, never
//! a silent pass. The firmware: `MOUTHPOSE_FIRMWARE_ELF=path` uses that ELF (it must exist);
//! otherwise the test runs `cargo build --release --locked` in `firmware-example/` itself
//! (`common::qemu::firmware_elf`, bounded by its `BUILD_LIMIT`; a no-op when `ci.sh` or the
//! script has built it already).
//! For an ELF with another grid (`MOUTHPOSE_FW_GRID_CELLS=2048 cargo build --release`), set
//! `MOUTHPOSE_E2E_CELLS=2048` too: both sides then use that capacity.
//!
//! # Nothing hangs
//! QEMU runs under `timeout` ([`QEMU_LIMIT_S`]) in its own process group, which [`Qemu`]'s
//! `Drop` terminates (then kills); every command is bounded ([`COMMAND_LIMIT`]) and killed
//! past its limit; every wait for output has a deadline.
//!
//! # QEMU's pty
//! QEMU prints `char device redirected to /dev/pts/N` on stdout before the guest runs (read
//! here through `stdbuf -oL`, the rest of stdout being the firmware's defmt log, decoded by
//! `defmt-print` into a file). QEMU discards what the guest writes while nobody holds the pty
//! open and notices an opened pty about a second later: `stream` speaks first and sends
//! `Hello` again after its timeout, so nothing more is needed here.
//!
//! The firmware logs what each frame cost it (`serve: frame ...`: instructions under
//! `-icount shift=0`, stack high-water); the test prints them per scene (docs/BENCHMARKS.md).

#![cfg(unix)]

mod common;
use common::qemu::{firmware_elf, Qemu};
use common::Guard;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::thread;
use std::time::{Duration, Instant};

use mouthpose::io::{read_ply, write_ply, PlyFormat};
use mouthpose_kernel::wire::{point_from_wire, point_to_wire};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_mouthpose");
/// The firmware's grid (its default build) and `fit --capacity`; `MOUTHPOSE_E2E_CELLS`
/// overrides it for an ELF built with another `MOUTHPOSE_FW_GRID_CELLS`.
fn cells() -> String {
    std::env::var("MOUTHPOSE_E2E_CELLS").unwrap_or_else(|_| "4096".into())
}

/// QEMU's own limit (`timeout`), in case everything else fails.
const QEMU_LIMIT_S: u32 = 600;
/// Any one `mouthpose` command.
const COMMAND_LIMIT: Duration = Duration::from_secs(240);
/// `stream --timeout-ms`: generous, for a slow or busy CI machine (an answer normally takes
/// well under a second under QEMU).
const STREAM_TIMEOUT_MS: &str = "10000";

const NORMAL_TOL: f64 = 1e-3;
const CENTRE_TOL_MM: f64 = 1e-2;

// ---- bounded processes ---------------------------------------------------------------------

/// What a finished command said.
struct Run {
    status: ExitStatus,
    stdout: String,
    stderr: String,
}

/// Runs `cmd` to completion within `limit`, capturing its output.
fn run_bounded(mut cmd: Command, limit: Duration, what: &str) -> Run {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("qemu_e2e: cannot start {what}: {e}"));
    let (out, err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
    let out = thread::spawn(move || read_all(out));
    let err = thread::spawn(move || read_all(err));
    let mut guard = Guard(child);
    let status = guard.wait_for(limit, what);
    Run {
        status,
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
    }
}

fn read_all(mut r: impl Read) -> String {
    let mut s = String::new();
    let _ = r.read_to_string(&mut s);
    s
}

fn mouthpose(args: &[&str]) -> Run {
    let mut cmd = Command::new(BIN);
    cmd.args(args);
    run_bounded(cmd, COMMAND_LIMIT, &format!("mouthpose {}", args.join(" ")))
}

fn json_lines(run: &Run, what: &str) -> Vec<Value> {
    run.stdout
        .lines()
        .map(|l| {
            serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("{what}: not JSON ({e}): {l}\nstderr: {}", run.stderr))
        })
        .collect()
}

// ---- what each frame cost the firmware -----------------------------------------------------

/// The `serve: frame` lines of the decoded firmware log `log`.
fn frame_costs(log: &str) -> Vec<FrameCost> {
    log.lines()
        .filter(|l| l.contains("serve: frame"))
        .map(FrameCost::parse)
        .collect()
}

/// One `serve: frame FrameCost { seq, calls, bytes_in, bytes_out, instructions, last_call },
/// StackUsage { size_bytes, used_bytes, current_bytes }` line.
#[derive(Debug, Clone, Copy)]
struct FrameCost {
    seq: u64,
    bytes_in: u64,
    instructions: u64,
    last_call: u64,
    stack_used: u64,
}

impl FrameCost {
    fn parse(line: &str) -> FrameCost {
        let field = |name: &str| -> u64 {
            let at = line
                .find(&format!("{name}: "))
                .unwrap_or_else(|| panic!("no {name} in {line:?}"));
            line[at + name.len() + 2..]
                .chars()
                .take_while(char::is_ascii_digit)
                .collect::<String>()
                .parse()
                .unwrap_or_else(|_| panic!("bad {name} in {line:?}"))
        };
        FrameCost {
            seq: field("seq"),
            bytes_in: field("bytes_in"),
            instructions: field("instructions"),
            last_call: field("last_call"),
            stack_used: field("used_bytes"),
        }
    }
}

// ---- scenes and comparisons ----------------------------------------------------------------

/// A scratch directory under the target's tmp dir, removed at the end unless the test failed.
struct Scratch(PathBuf);

impl Scratch {
    fn new() -> Scratch {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("qemu_e2e");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create the scratch directory");
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if thread::panicking() {
            eprintln!(
                "qemu_e2e: scenes and the firmware log kept in {}",
                self.0.display()
            );
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// `mouthpose synth --count 1 --seed SEED --perturb PERTURB` into `root/NAME`; returns that
/// directory.
fn synth_one_per_cell(root: &Path, name: &str, seed: &str, perturb: &str) -> PathBuf {
    let out = root.join(name);
    let out_s = out.display().to_string();
    let run = mouthpose(&[
        "synth",
        "--out",
        &out_s,
        "--count",
        "1",
        "--seed",
        seed,
        "--perturb",
        perturb,
    ]);
    assert!(
        run.status.success(),
        "mouthpose synth failed: {}",
        run.stderr
    );
    out
}

/// `mouthpose synth --count 1`: one scene of each state, clean and with a spoon.
fn synth_scenes(root: &Path) -> Vec<PathBuf> {
    let out = synth_one_per_cell(root, "scenes", "7", "none,spoon");
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&out)
        .expect("synth wrote its directory")
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    for state in ["closed", "half_open", "open"] {
        assert!(
            dirs.iter()
                .any(|d| d.file_name().unwrap().to_string_lossy().starts_with(state)),
            "no {state} scene in {dirs:?}"
        );
    }
    dirs
}

/// Seed 4242's first half-open scene with a spoon: with the state given, its inner contour
/// cannot be fitted and the estimate is the partial one (`host-bridge/tests/pipeline.rs`).
fn partial_scene(root: &Path) -> PathBuf {
    let dir = synth_one_per_cell(root, "partial", "4242", "spoon").join("half_open_spoon_0000");
    assert!(dir.is_dir(), "no {}", dir.display());
    dir
}

/// The scene's cloud as the device receives it: 0.01 mm fixed point, non-finite points
/// dropped (what `stream` sends).
fn wire_cloud(scene: &Path, out: &Path) -> PathBuf {
    let points = read_ply(&scene.join("cloud.ply")).expect("read cloud.ply");
    let sent: Vec<[f32; 3]> = points
        .iter()
        .filter_map(|p| point_to_wire(*p).ok().map(point_from_wire))
        .collect();
    let name = scene.file_name().unwrap().to_string_lossy().into_owned();
    let path = out.join(format!("{name}.wire.ply"));
    write_ply(&path, &sent, PlyFormat::BinaryLittleEndian).expect("write the wire cloud");
    path
}

/// `.../open_none_0000` or `.../open_none_0000/cloud.ply` -> `open_none_0000`.
fn scene_name(input: &str) -> String {
    let p = Path::new(input);
    let p = if p.extension().is_some_and(|e| e == "ply") {
        p.parent().unwrap_or(p)
    } else {
        p
    };
    p.file_name()
        .map_or_else(|| input.to_string(), |n| n.to_string_lossy().into_owned())
}

fn vec3(v: &Value, key: &str) -> [f64; 3] {
    let a = v[key]
        .as_array()
        .unwrap_or_else(|| panic!("no {key} in {v}"));
    [0, 1, 2].map(|i| a[i].as_f64().expect("number"))
}

fn max_diff(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max)
}

fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    let dot: f64 = (0..3).map(|i| a[i] * b[i]).sum();
    let n = |v: [f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    (dot / (n(a) * n(b))).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Asserts that the device's line `got` is the in-process line `want`.
fn assert_same(label: &str, got: &Value, want: &Value) {
    assert_eq!(got["ok"], want["ok"], "{label}: device {got}\nfit {want}");
    if want["ok"] != true {
        assert_eq!(
            got["error"], want["error"],
            "{label}: the device's error differs from fit's"
        );
        return;
    }
    assert_eq!(got["state"], want["state"], "{label}: state");
    assert_eq!(
        got["state_source"], want["state_source"],
        "{label}: state source"
    );
    assert_eq!(got["mode"], want["mode"], "{label}: mode");
    assert_eq!(got["points"], want["points"], "{label}: point counts");
    let dn = max_diff(vec3(got, "normal"), vec3(want, "normal"));
    assert!(
        dn <= NORMAL_TOL,
        "{label}: normals differ by {dn}: {} vs {}",
        got["normal"],
        want["normal"]
    );
    let dc = max_diff(vec3(got, "centre_mm"), vec3(want, "centre_mm"));
    assert!(
        dc <= CENTRE_TOL_MM,
        "{label}: centres differ by {dc} mm: {} vs {}",
        got["centre_mm"],
        want["centre_mm"]
    );
    assert_eq!(
        got["model"]["kind"], want["model"]["kind"],
        "{label}: model kind"
    );
    assert_eq!(
        got["link"]["retries"], 0,
        "{label}: a pty needs no retries: {}",
        got["link"]
    );
}

/// One streamed input, for the cost table.
struct Streamed {
    label: String,
    points: u64,
    /// Occupied voxels (`None`: the kernel's answer was an error).
    voxels: Option<u64>,
    wire_bytes_per_point: f64,
}

#[test]
fn firmware_under_qemu_answers_like_fit() {
    let t_start = Instant::now();
    let scratch = Scratch::new();
    let elf = firmware_elf();
    let scenes = synth_scenes(&scratch.0);
    let scene_args: Vec<String> = scenes.iter().map(|p| p.display().to_string()).collect();
    let cells = cells();
    let cells = cells.as_str();
    let qemu = Qemu::boot(&elf, scratch.0.join("firmware.log"), None, QEMU_LIMIT_S);
    eprintln!(
        "qemu_e2e: firmware {} serving on {} (booted in {:.1} s)",
        elf.display(),
        qemu.pty,
        t_start.elapsed().as_secs_f64()
    );

    let mut streamed: Vec<Streamed> = Vec::new();
    let mut record = |lines: &[Value], kind: &str| {
        for v in lines {
            let label = format!(
                "{} ({kind})",
                scene_name(v["input"].as_str().unwrap_or("?"))
            );
            streamed.push(Streamed {
                label,
                points: v["points"]["input"].as_u64().unwrap_or(0),
                voxels: v["points"]["voxels"].as_u64(),
                wire_bytes_per_point: v["link"]["bytes_per_masked_pixel"].as_f64().unwrap_or(0.0),
            });
        }
    };

    // Depth frames, with the default options and with other ones.
    for options in [
        &[][..],
        &["--mode", "paper", "--voxel", "2", "--state", "open"][..],
    ] {
        let mut args = vec![
            "stream",
            "--port",
            &qemu.pty,
            "--json",
            "--timeout-ms",
            STREAM_TIMEOUT_MS,
            "--capacity",
            cells,
            "--prefer",
            "depth",
        ];
        args.extend_from_slice(options);
        args.extend(scene_args.iter().map(String::as_str));
        let run = mouthpose(&args);
        assert!(
            run.status.code() == Some(0) || run.status.code() == Some(3),
            "stream {options:?} failed ({}): {}\nfirmware log:\n{}",
            run.status,
            run.stderr,
            qemu.log_text()
        );
        let got = json_lines(&run, "stream");
        let mut fit_args = vec!["fit", "--json", "--capacity", cells, "--prefer", "depth"];
        fit_args.extend_from_slice(options);
        fit_args.extend(scene_args.iter().map(String::as_str));
        let want = json_lines(&mouthpose(&fit_args), "fit");
        assert_eq!(
            got.len(),
            scenes.len(),
            "one stream line per scene: {}",
            run.stdout
        );
        assert_eq!(want.len(), scenes.len(), "one fit line per scene");
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(g["input"], w["input"]);
            let label = format!("depth {options:?} {}", w["input"]);
            assert_same(&label, g, w);
            eprintln!(
                "qemu_e2e: ok  {label}: state {} normal {} ({} masked pixels, {} B per pixel)",
                g["state"], g["normal"], g["points"]["input"], g["link"]["bytes_per_masked_pixel"]
            );
        }
        record(
            &got,
            if options.is_empty() {
                "depth"
            } else {
                "depth, paper 2 mm open"
            },
        );
    }

    // A given half-open mouth whose inner contour cannot be fitted (the spoon of seed 4242's
    // first half-open scene hides most of it): the partial estimate, the deepest opening path.
    let partial = partial_scene(&scratch.0);
    let partial_arg = partial.display().to_string();
    let options = [
        "--json",
        "--capacity",
        cells,
        "--prefer",
        "depth",
        "--state",
        "half-open",
        &partial_arg,
    ];
    let mut args = vec![
        "stream",
        "--port",
        &qemu.pty,
        "--timeout-ms",
        STREAM_TIMEOUT_MS,
    ];
    args.extend(options);
    let run = mouthpose(&args);
    assert!(
        run.status.code() == Some(0),
        "stream (partial opening) failed ({}): {}\nfirmware log:\n{}",
        run.status,
        run.stderr,
        qemu.log_text()
    );
    let got = json_lines(&run, "stream");
    let mut fit_args = vec!["fit"];
    fit_args.extend(options);
    let want = json_lines(&mouthpose(&fit_args), "fit (partial opening)");
    assert_eq!((got.len(), want.len()), (1, 1));
    let label = format!("depth [\"--state\", \"half-open\"] {}", want[0]["input"]);
    assert_same(&label, &got[0], &want[0]);
    let flags = got[0]["quality"]["flags"].to_string();
    assert!(
        flags.contains("no_curve_fit"),
        "{label}: not the partial estimate: {}",
        got[0]
    );
    eprintln!(
        "qemu_e2e: ok  {label}: state {} normal {} (partial estimate, flags {flags})",
        got[0]["state"], got[0]["normal"]
    );
    record(&got, "depth, partial opening");

    // Clouds (`--prefer cloud` picks each scene's cloud.ply).
    let mut args = vec![
        "stream",
        "--port",
        &qemu.pty,
        "--json",
        "--timeout-ms",
        STREAM_TIMEOUT_MS,
        "--capacity",
        cells,
        "--prefer",
        "cloud",
    ];
    args.extend(scene_args.iter().map(String::as_str));
    let run = mouthpose(&args);
    assert!(
        run.status.code() == Some(0) || run.status.code() == Some(3),
        "stream --prefer cloud failed ({}): {}\nfirmware log:\n{}",
        run.status,
        run.stderr,
        qemu.log_text()
    );
    let got = json_lines(&run, "stream");
    assert_eq!(
        got.len(),
        scenes.len(),
        "one stream line per scene: {}",
        run.stdout
    );
    let wire: Vec<String> = scenes
        .iter()
        .map(|s| wire_cloud(s, &scratch.0).display().to_string())
        .collect();
    let mut fit_args = vec!["fit", "--json", "--capacity", cells];
    fit_args.extend(wire.iter().map(String::as_str));
    let want = json_lines(&mouthpose(&fit_args), "fit (wire clouds)");
    let mut fit_args = vec!["fit", "--json", "--capacity", cells, "--prefer", "cloud"];
    fit_args.extend(scene_args.iter().map(String::as_str));
    let file = json_lines(&mouthpose(&fit_args), "fit (cloud.ply)");
    for ((g, w), f) in got.iter().zip(&want).zip(&file) {
        let label = format!("cloud {}", g["input"]);
        assert_same(&label, g, w);
        let vs_file = if f["ok"] == true && g["ok"] == true {
            format!(
                "fit on cloud.ply itself: state {}, normal {:.3} deg away",
                f["state"],
                angle_deg(vec3(g, "normal"), vec3(f, "normal"))
            )
        } else {
            format!("fit on cloud.ply itself: ok={}", f["ok"])
        };
        eprintln!(
            "qemu_e2e: ok  {label}: state {} normal {} ({} points); {vs_file}",
            g["state"], g["normal"], g["points"]["input"]
        );
    }
    record(&got, "cloud");

    // What each frame cost the firmware.
    let log = qemu.log_text();
    let costs = frame_costs(&log);
    // The boot self-test's 3,000-point frame needs about 2,200 cells: a smaller grid fails it
    // (CapacityExceeded, then the firmware serves anyway), which is expected there.
    let small_grid_selftest = "ERROR selftest: FAIL kernel error CapacityExceeded";
    let log_checked = if cells == "4096" {
        assert!(
            log.contains("selftest: PASS"),
            "the boot self-test did not pass:\n{log}"
        );
        log.clone()
    } else {
        log.lines()
            .filter(|l| !l.starts_with(small_grid_selftest))
            .collect::<Vec<_>>()
            .join("\n")
    };
    for bad in ["RX lost bytes", "panic", "HardFault", "ERROR"] {
        assert!(
            !log_checked.contains(bad),
            "`{bad}` in the firmware log:\n{log}"
        );
    }
    assert_eq!(
        costs.len(),
        streamed.len(),
        "one `serve: frame` line per streamed frame:\n{log}"
    );
    eprintln!(
        "\nqemu_e2e: what each frame cost the firmware (QEMU, -icount shift=0: instructions)"
    );
    eprintln!(
        "{:<44} {:>7} {:>7} {:>8} {:>6} {:>12} {:>12} {:>7}",
        "input", "points", "voxels", "bytes in", "B/pt", "instructions", "of which end", "stack"
    );
    for (s, c) in streamed.iter().zip(&costs) {
        eprintln!(
            "{:<44} {:>7} {:>7} {:>8} {:>6.3} {:>12} {:>12} {:>7}",
            s.label,
            s.points,
            s.voxels
                .map_or_else(|| "error".to_string(), |v| v.to_string()),
            c.bytes_in,
            s.wire_bytes_per_point,
            c.instructions,
            c.last_call,
            c.stack_used
        );
        assert!(c.seq > 0 && c.instructions >= c.last_call);
    }
    drop(qemu);
    eprintln!(
        "qemu_e2e: {} frames through the firmware in {:.1} s",
        streamed.len(),
        t_start.elapsed().as_secs_f64()
    );
}
