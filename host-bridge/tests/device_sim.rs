//! `mouthpose stream` against `mouthpose device-sim` (the kernel's `Service` on a pty): the
//! device's answers must be `mouthpose fit --capacity 4096`'s, and a missing, dead or stalled
//! device must give a typed error and an exit status, never a panic or a hang.
//!
//! Every child process is killed when its guard drops, and every wait is bounded.

#![cfg(unix)]

mod common;
use common::Guard;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::sync::OnceLock;
use std::thread;
use std::time::{Duration, Instant};

use clap::Parser;
use mouthpose::commands::fit::{self, FitArgs};
use mouthpose::synth::{generate, write_scene, MouthState, Perturb, SceneSpec};
use mouthpose_kernel::wire::{point_from_wire, point_to_wire};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_mouthpose");
/// Longest any one command may take (debug builds are slow).
const COMMAND_LIMIT: Duration = Duration::from_secs(180);

/// Lines of a child's pipe, read on a thread.
fn lines_of(pipe: impl Read + Send + 'static) -> Receiver<String> {
    let (tx, rx) = mpsc::channel();
    thread::spawn(move || {
        for line in BufReader::new(pipe).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// A running device-sim and the pty it listens on.
struct Sim {
    guard: Guard,
    port: String,
}

impl Sim {
    fn start() -> Sim {
        let mut child = Command::new(BIN)
            .arg("device-sim")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn device-sim");
        let stdout = child.stdout.take().expect("stdout");
        let guard = Guard(child);
        let first = lines_of(stdout)
            .recv_timeout(Duration::from_secs(30))
            .expect("device-sim printed no first line within 30 s");
        let port = first
            .strip_prefix("device-sim: listening on ")
            .unwrap_or_else(|| panic!("unexpected first line {first:?}"))
            .to_string();
        assert!(Path::new(&port).exists(), "{port} does not exist");
        Sim { guard, port }
    }

    fn pid(&self) -> u32 {
        self.guard.0.id()
    }
}

/// What a finished command said.
struct Run {
    status: ExitStatus,
    stdout: String,
    stderr: String,
}

impl Run {
    fn json_lines(&self) -> Vec<Value> {
        self.stdout
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
            .collect()
    }
}

/// Runs the binary with `args`, bounded by [`COMMAND_LIMIT`].
fn run(args: &[&str]) -> Run {
    let mut child = Command::new(BIN)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn mouthpose");
    let (out, err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
    let out = thread::spawn(move || read_all(out));
    let err = thread::spawn(move || read_all(err));
    let mut guard = Guard(child);
    let status = guard.wait_for(COMMAND_LIMIT, &format!("mouthpose {args:?}"));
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

/// `mouthpose fit ARGS` in-process.
fn fit_json(args: &[&str]) -> Vec<Value> {
    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        fit: FitArgs,
    }
    let cli = Cli::try_parse_from(std::iter::once("fit").chain(args.iter().copied()))
        .expect("fit arguments");
    let mut out = Vec::new();
    fit::run(&cli.fit, &mut out).expect("fit runs");
    String::from_utf8(out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Synthetic scenes of every state, clean, plus a spoon and a poor segmentation; generated
/// once per test run.
fn scenes() -> &'static [String] {
    static SCENES: OnceLock<Vec<String>> = OnceLock::new();
    SCENES.get_or_init(|| {
        let root = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("device_sim_scenes");
        let _ = std::fs::remove_dir_all(&root);
        let cells = [
            (MouthState::Closed, Perturb::None),
            (MouthState::HalfOpen, Perturb::None),
            (MouthState::Open, Perturb::None),
            (MouthState::Open, Perturb::Spoon),
            (MouthState::HalfOpen, Perturb::PoorSeg),
        ];
        cells
            .iter()
            .enumerate()
            .map(|(i, &(state, perturb))| {
                let spec = SceneSpec::for_cell(state, perturb, 35.0, [200.0, 350.0]);
                let dir = root.join(format!("{}_{}", state.name(), perturb.name()));
                write_scene(&dir, &generate(&spec, 1000 + i as u64)).expect("write scene");
                dir.display().to_string()
            })
            .collect()
    })
}

/// `v` without the keys that differ between a device and an in-process run.
fn comparable(v: &Value, drop: &[&str]) -> Value {
    let mut v = v.clone();
    if let Some(m) = v.as_object_mut() {
        for k in drop {
            m.remove(*k);
        }
    }
    v
}

fn normal(v: &Value) -> [f64; 3] {
    let n = v["normal"].as_array().expect("normal");
    [0, 1, 2].map(|i| n[i].as_f64().unwrap())
}

fn stream_args<'a>(port: &'a str, extra: &[&'a str], inputs: &'a [String]) -> Vec<&'a str> {
    let mut a = vec!["stream", "--port", port, "--json", "--timeout-ms", "5000"];
    a.extend_from_slice(extra);
    a.extend(inputs.iter().map(String::as_str));
    a
}

/// Checks the `link` object of a device result and returns (bytes sent, round trip ms, bytes
/// per masked pixel).
fn check_link(v: &Value) -> (u64, f64, f64) {
    let l = &v["link"];
    let sent = l["bytes_sent"].as_u64().expect("bytes_sent");
    let received = l["bytes_received"].as_u64().expect("bytes_received");
    let rt = l["round_trip_ms"].as_f64().expect("round_trip_ms");
    let per = l["bytes_per_masked_pixel"]
        .as_f64()
        .expect("bytes_per_masked_pixel");
    assert!(sent > 0 && received > 0 && rt > 0.0, "{l}");
    assert_eq!(l["retries"], 0, "a clean pty needs no retries: {l}");
    if v["ok"] == true {
        let total_ms = v["timing_us"]["total"].as_f64().unwrap() / 1000.0;
        assert!(
            (total_ms - rt).abs() < 0.01,
            "timing_us.total is the round trip: {v}"
        );
    }
    (sent, rt, per)
}

#[test]
fn depth_frames_on_the_device_equal_fit() {
    let sim = Sim::start();
    let mut inputs = scenes().to_vec();
    inputs.push("no-such-input.ply".into());
    for options in [
        &[][..],
        &["--mode", "paper", "--voxel", "2", "--state", "open"][..],
        &["--no-skin"][..],
    ] {
        let mut args = stream_args(&sim.port, options, &inputs);
        args.extend(["--prefer", "depth"]);
        let got = run(&args);
        assert_eq!(
            got.status.code(),
            Some(3),
            "one input is missing: {}",
            got.stderr
        );
        let mut fit_args = vec!["--json", "--capacity", "4096", "--prefer", "depth"];
        fit_args.extend_from_slice(options);
        fit_args.extend(inputs.iter().map(String::as_str));
        let want = fit_json(&fit_args);
        let got = got.json_lines();
        assert_eq!(got.len(), inputs.len(), "one line per input");
        for (g, w) in got.iter().zip(&want) {
            if g["input"] == "no-such-input.ply" {
                assert_eq!(g, w, "a bad input is reported like fit reports it");
                continue;
            }
            let (sent, rt, per) = check_link(g);
            eprintln!(
                "{} ({}): {sent} B sent, {per} B per pixel sent, {rt} ms round trip",
                g["input"],
                g["state"].as_str().unwrap_or("error"),
            );
            assert!(
                per < 2.0,
                "depth rows are the compact form: {per} B per pixel"
            );
            // The skin ring goes along unless left out (or unused: the paper mode).
            let ring = g["link"]["skin_pixels"].as_u64().expect("skin_pixels");
            let none = options.contains(&"--no-skin") || options.contains(&"paper");
            assert_eq!(
                ring == 0,
                none,
                "{ring} ring pixels: {} {options:?}",
                g["input"]
            );
            // Depth rows reach the same estimator bit for bit: everything but the clock agrees.
            assert_eq!(
                comparable(g, &["timing_us", "link"]),
                comparable(w, &["timing_us"]),
                "options {options:?}"
            );
        }
    }
    // A second session on the same pty, with the explicit --depth form.
    let dir = Path::new(&scenes()[2]);
    let files =
        ["depth.png", "mask.png", "intrinsics.json"].map(|f| dir.join(f).display().to_string());
    let got = run(&[
        "stream",
        "--port",
        &sim.port,
        "--json",
        "--depth",
        &files[0],
        "--mask",
        &files[1],
        "--intrinsics",
        &files[2],
    ]);
    assert!(got.status.success(), "{}", got.stderr);
    let want = fit_json(&[
        "--json",
        "--capacity",
        "4096",
        "--depth",
        &files[0],
        "--mask",
        &files[1],
        "--intrinsics",
        &files[2],
    ]);
    let got = got.json_lines();
    assert_eq!(got.len(), 1);
    assert_eq!(
        comparable(&got[0], &["timing_us", "link"]),
        comparable(&want[0], &["timing_us"])
    );
}

#[test]
fn point_clouds_on_the_device_equal_fit() {
    let sim = Sim::start();
    let inputs = scenes();
    // The wire carries points in 0.01 mm fixed point: fit on those very points agrees exactly,
    // fit on the file's f32 points agrees in state, within a small angle.
    let qdir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("device_sim_quantised");
    let _ = std::fs::remove_dir_all(&qdir);
    std::fs::create_dir_all(&qdir).unwrap();
    let quantised: Vec<String> = inputs
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let pts = mouthpose::io::read_ply(&Path::new(d).join("cloud.ply")).unwrap();
            let q: Vec<[f32; 3]> = pts
                .iter()
                .map(|p| point_from_wire(point_to_wire(*p).unwrap()))
                .collect();
            let path = qdir.join(format!("{i}.ply"));
            mouthpose::io::write_ply(&path, &q, mouthpose::io::PlyFormat::BinaryLittleEndian)
                .unwrap();
            path.display().to_string()
        })
        .collect();
    for options in [&[][..], &["--anchor", "open3d", "--voxel", "1.5"][..]] {
        let mut args = stream_args(&sim.port, options, inputs);
        args.extend(["--prefer", "cloud"]);
        let got = run(&args);
        assert!(
            got.status.code() == Some(0) || got.status.code() == Some(3),
            "{}",
            got.stderr
        );
        let got = got.json_lines();
        let mut fit_args = vec!["--json", "--capacity", "4096"];
        fit_args.extend_from_slice(options);
        let mut exact = fit_args.clone();
        exact.extend(quantised.iter().map(String::as_str));
        let exact = fit_json(&exact);
        fit_args.extend(["--prefer", "cloud"]);
        fit_args.extend(inputs.iter().map(String::as_str));
        let raw = fit_json(&fit_args);
        assert_eq!(got.len(), inputs.len());
        for ((g, e), r) in got.iter().zip(&exact).zip(&raw) {
            let (sent, rt, per) = check_link(g);
            assert_eq!(g["input"], r["input"]);
            assert_eq!(
                comparable(g, &["timing_us", "link", "input", "truth_error"]),
                comparable(e, &["timing_us", "input", "truth_error"]),
                "options {options:?}"
            );
            if g["ok"] != true || r["ok"] != true {
                continue;
            }
            assert_eq!(g["points"]["input"], r["points"]["input"]);
            assert_eq!(g["points"]["valid"], r["points"]["valid"]);
            let (a, b) = (normal(g), normal(r));
            let dot: f64 = (0..3).map(|i| a[i] * b[i]).sum();
            let deg = dot.clamp(-1.0, 1.0).acos().to_degrees();
            eprintln!(
                "{}: {sent} B sent, {per} B per point, {rt} ms round trip; fit on the file: {} vs {}, normals {deg:.3} deg apart",
                g["input"], g["state"], r["state"]
            );
            // Clean scenes are far from any state boundary; a perturbed one (spoon, poor
            // segmentation) may sit on one, where 0.005 mm of rounding can tip it.
            if g["input"].as_str().is_some_and(|i| i.contains("_none/")) {
                assert_eq!(g["state"], r["state"], "{g}\n{r}");
                assert!(deg < 1.0, "{deg} deg: {g}\n{r}");
            }
        }
    }
}

#[test]
fn a_missing_port_is_a_clear_error() {
    let got = run(&[
        "stream",
        "--port",
        "/dev/no-such-mouthpose-port",
        "--json",
        &scenes()[0],
    ]);
    assert_eq!(got.status.code(), Some(1));
    assert!(
        got.stderr
            .contains("no such port /dev/no-such-mouthpose-port; run `mouthpose ports`"),
        "{}",
        got.stderr
    );
    assert!(!got.stderr.contains("panicked"), "{}", got.stderr);
    assert!(got.stdout.is_empty());
    // Something that is not a serial port.
    let got = run(&["stream", "--port", "/dev/null", &scenes()[0]]);
    assert_eq!(got.status.code(), Some(1));
    assert!(
        got.stderr.contains("cannot use /dev/null as a serial port"),
        "{}",
        got.stderr
    );
}

#[test]
fn ports_lists_or_says_none() {
    let got = run(&["ports"]);
    assert!(got.status.success(), "{}", got.stderr);
    assert!(!got.stdout.trim().is_empty());
    for line in got
        .stdout
        .lines()
        .filter(|l| !l.starts_with("no serial ports"))
    {
        assert!(line.contains('\t'), "PATH<TAB>TYPE: {line}");
    }
}

/// Streams many copies of one scene and does `to_device` to device-sim once the first result
/// is in; returns the exit status, the lines, stderr and the time from `to_device` to the exit.
fn stream_and_then(
    to_device: impl FnOnce(&mut Sim),
    timeout_ms: &str,
) -> (ExitStatus, Vec<Value>, String, Duration) {
    let mut sim = Sim::start();
    let inputs: Vec<String> = std::iter::repeat_n(scenes()[1].clone(), 40).collect();
    let mut args = vec!["stream", "--port", &sim.port, "--json", "--retries", "1"];
    args.extend(["--timeout-ms", timeout_ms]);
    args.extend(inputs.iter().map(String::as_str));
    let mut child = Command::new(BIN)
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn stream");
    let lines = lines_of(child.stdout.take().unwrap());
    let err = child.stderr.take().unwrap();
    let err = thread::spawn(move || read_all(err));
    let mut guard = Guard(child);
    let first = lines.recv_timeout(COMMAND_LIMIT).expect("no first result");
    let t0 = Instant::now();
    to_device(&mut sim);
    let status = guard.wait_for(Duration::from_secs(60), "stream after the device went away");
    let took = t0.elapsed();
    let mut all = vec![first];
    all.extend(lines.iter());
    let values = all
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    drop(sim);
    (status, values, err.join().unwrap(), took)
}

#[test]
fn killing_device_sim_mid_run_is_an_error_not_a_hang() {
    let (status, lines, stderr, took) = stream_and_then(
        |sim| {
            let _ = sim.guard.0.kill();
            let _ = sim.guard.0.wait();
        },
        "500",
    );
    eprintln!("stream ended {took:?} after device-sim was killed");
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains("the link failed"), "{stderr}");
    assert_eq!(lines.len(), 40, "every input is reported");
    assert_eq!(lines[0]["ok"], true);
    let failed: Vec<&Value> = lines.iter().filter(|l| l["ok"] == false).collect();
    assert!(!failed.is_empty());
    let kind = failed[0]["error"]["kind"].as_str().unwrap();
    // The pty hangs up at once ("disconnected"); a frame already in flight may time out first.
    assert!(kind == "disconnected" || kind == "timeout", "{}", failed[0]);
    for l in &failed[1..] {
        assert_eq!(l["error"]["kind"], "not_sent", "{l}");
    }
    assert!(took < Duration::from_secs(10), "{took:?}");
}

#[test]
fn a_stalled_device_times_out_naming_the_frame() {
    let stop = |sim: &mut Sim| {
        let ok = Command::new("kill")
            .args(["-STOP", &sim.pid().to_string()])
            .status()
            .expect("kill -STOP");
        assert!(ok.success());
    };
    let (status, lines, stderr, took) = stream_and_then(stop, "300");
    eprintln!("stream ended {took:?} after device-sim was stopped");
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let failed: Vec<&Value> = lines.iter().filter(|l| l["ok"] == false).collect();
    assert_eq!(lines.len(), 40, "every input is reported");
    let e = &failed[0]["error"];
    assert_eq!(e["kind"], "timeout", "{e}");
    let msg = e["message"].as_str().unwrap();
    assert!(
        msg.contains(&format!("to frame {} (seq", scenes()[1]))
            && msg.contains("2 attempt(s) of 300 ms"),
        "{msg}"
    );
    // Two attempts at the frame, two at the Ping that finds the device gone, and slack.
    assert!(took < Duration::from_secs(8), "{took:?}");
}
