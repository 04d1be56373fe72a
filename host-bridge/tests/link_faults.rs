//! Link faults: `mouthpose stream` through `mouthpose relay`, which injects seeded faults both
//! ways (bit flips, dropped and inserted bytes, truncated frames, garbage between frames,
//! delays, and device resets in the middle of a frame), to device-sim and to the firmware
//! under QEMU.
//!
//! Over thousands of small frames (every mouth state, depth frames and clouds):
//! - no corrupted result is accepted: every answer is compared with `mouthpose fit --capacity
//!   4096` in-process on the same input (clouds as the device gets them, in 0.01 mm fixed
//!   point), and `stream --verify` counts the same independently; undetected must be 0;
//! - every frame is either answered or reported lost with a reason (`timeout` or
//!   `link_failed`, with the exchange, the attempts and the last fault), never dropped, never
//!   "not sent";
//! - the session recovers by itself: after the fault burst (the relay's injection is turned
//!   off with `SIGUSR1`) every frame is answered, with no retries but for a stalled machine,
//!   and device resets were followed by a new handshake (`reconnects`).
//!
//! Each run prints its figures (sent / corrupted / detected / retried / lost / undetected) as a
//! Markdown table row for `docs/RELIABILITY.md`. Every child process is killed when its guard
//! drops, and every wait is bounded. The QEMU run needs what `qemu_e2e` needs (`qemu-system-arm`,
//! `defmt-print`, the firmware ELF or the thumbv7em target to build it) and fails loudly
//! without it.

#![cfg(unix)]

mod common;
use common::qemu::{firmware_elf, Qemu};
use common::Guard;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::thread;
use std::time::{Duration, Instant};

use clap::Parser;
use mouthpose::commands::fit::{self, FitArgs};
use mouthpose::synth::{generate, write_scene, MouthState, Perturb, SceneSpec};
use mouthpose_kernel::wire::{point_from_wire, point_to_wire};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_mouthpose");

/// Every fault kind, both directions; rare long delays towards the host (longer than the
/// timeout: late answers to abandoned attempts must be ignored, not taken).
const FAULTS: &str = "flip=0.004,drop=0.003,insert=0.003,truncate=0.003,garbage=0.003,\
                      delay=0.01:20,to-host.delay=0.004:400,reset=0.002";

/// Frames after the one whose line triggered the end of the burst that may still have been
/// sent with faults (the stream may be a few frames ahead of the test reading its lines); every
/// frame after them must be answered.
const SETTLE_FRAMES: usize = 10;
/// Retries allowed among those clean frames (a stall of the machine longer than the timeout).
const CLEAN_RETRIES_MAX: u64 = 2;

/// Normals and centres of the firmware's answers may differ from the host's in the last bits
/// (f32 on the M4F); the same tolerances as `stream --verify` and `qemu_e2e`.
const NORMAL_TOL: f64 = 1e-3;
const CENTRE_TOL_MM: f64 = 1e-2;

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

/// A scratch directory under the target's tmp dir.
fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the scratch directory");
    dir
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

/// Small scenes (the mouth 700-900 mm away: a few hundred masked pixels, so that frames are
/// fast) of every state, clean and perturbed, each as a depth frame and as a cloud, with the
/// in-process kernel's answer for each.
struct Scenes {
    /// Depth frame (the scene directory) and cloud (its `cloud.ply`), alternately.
    inputs: Vec<String>,
    /// `fit --json --capacity 4096` for each input (clouds: on the cloud as sent).
    want: Vec<Value>,
}

fn scenes(root: &Path) -> Scenes {
    let cells = [
        (MouthState::Closed, Perturb::None),
        (MouthState::HalfOpen, Perturb::None),
        (MouthState::Open, Perturb::None),
        (MouthState::Open, Perturb::Spoon),
        (MouthState::Closed, Perturb::Spoon),
        (MouthState::HalfOpen, Perturb::PoorSeg),
    ];
    let mut dirs = Vec::new();
    let mut quantised = Vec::new();
    for (i, &(state, perturb)) in cells.iter().enumerate() {
        let spec = SceneSpec::for_cell(state, perturb, 30.0, [700.0, 900.0]);
        let dir = root.join(format!("{}_{}", state.name(), perturb.name()));
        write_scene(&dir, &generate(&spec, 4000 + i as u64)).expect("write scene");
        let pts = mouthpose::io::read_ply(&dir.join("cloud.ply")).expect("read cloud.ply");
        let q: Vec<[f32; 3]> = pts
            .iter()
            .filter_map(|p| point_to_wire(*p).ok().map(point_from_wire))
            .collect();
        let qpath = root.join(format!("{i}.wire.ply"));
        mouthpose::io::write_ply(&qpath, &q, mouthpose::io::PlyFormat::BinaryLittleEndian)
            .expect("write the wire cloud");
        dirs.push(dir.display().to_string());
        quantised.push(qpath.display().to_string());
    }
    let mut args = vec!["--json", "--capacity", "4096", "--prefer", "depth"];
    args.extend(dirs.iter().map(String::as_str));
    let depth = fit_json(&args);
    let mut args = vec!["--json", "--capacity", "4096"];
    args.extend(quantised.iter().map(String::as_str));
    let cloud = fit_json(&args);
    let mut inputs = Vec::new();
    let mut want = Vec::new();
    for i in 0..dirs.len() {
        inputs.push(dirs[i].clone());
        want.push(depth[i].clone());
        inputs.push(format!("{}/cloud.ply", dirs[i]));
        want.push(cloud[i].clone());
    }
    let states: Vec<String> = want
        .iter()
        .map(|w| {
            w["state"]
                .as_str()
                .map_or_else(|| format!("error {}", w["error"]["kind"]), str::to_string)
        })
        .collect();
    eprintln!("link_faults: the inputs' in-process answers: {states:?}");
    Scenes { inputs, want }
}

/// A child that prints `PREFIX /dev/pts/N` first (device-sim, relay), its stderr to a file.
fn spawn_listening(args: &[&str], prefix: &str, stderr: &Path) -> (Guard, String) {
    let mut child = Command::new(BIN)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(stderr).expect("stderr file"))
        .spawn()
        .unwrap_or_else(|e| panic!("spawn mouthpose {args:?}: {e}"));
    let stdout = child.stdout.take().expect("stdout");
    let guard = Guard(child);
    let first = lines_of(stdout)
        .recv_timeout(Duration::from_secs(30))
        .unwrap_or_else(|_| panic!("mouthpose {args:?} printed no first line within 30 s"));
    let path = first
        .strip_prefix(prefix)
        .unwrap_or_else(|| panic!("unexpected first line {first:?}"))
        .to_string();
    assert!(Path::new(&path).exists(), "{path} does not exist");
    (guard, path)
}

fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .expect("kill");
    assert!(ok.success(), "kill {sig} {pid}");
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

/// `v` without the keys that differ between a device and an in-process run.
fn comparable(v: &Value) -> Value {
    let mut v = v.clone();
    if let Some(m) = v.as_object_mut() {
        for k in ["timing_us", "link", "input", "truth_error"] {
            m.remove(k);
        }
    }
    v
}

/// Whether the device's answer `got` is the in-process `want`: the same JSON (but the clock
/// and the link) with `exact`, else the same state, counts and error, normals and centres
/// within the tolerances.
fn same_answer(got: &Value, want: &Value, exact: bool) -> bool {
    if exact || want["ok"] != true || got["ok"] != true {
        return comparable(got) == comparable(want);
    }
    ["state", "state_source", "mode", "points"]
        .iter()
        .all(|k| got[k] == want[k])
        && got["model"]["kind"] == want["model"]["kind"]
        && max_diff(vec3(got, "normal"), vec3(want, "normal")) <= NORMAL_TOL
        && max_diff(vec3(got, "centre_mm"), vec3(want, "centre_mm")) <= CENTRE_TOL_MM
}

/// What the kernel can answer instead of an estimate (`error.kind` of a typed kernel error).
fn is_link_loss(kind: &str) -> bool {
    matches!(kind, "timeout" | "link_failed")
}

/// One run's setup.
struct FaultRun<'a> {
    label: &'a str,
    /// The device's tty.
    device: &'a str,
    /// How the relay resets it (`--reset-pid PID` / `--reset-qemu SOCKET`).
    reset: Vec<String>,
    seed: u64,
    frames: usize,
    /// Frames streamed with the injection on; the rest go over a clean line.
    burst: usize,
    timeout_ms: u64,
    retries: u32,
    /// Compare the answers bit for bit (device-sim) or within tolerances (the firmware).
    exact: bool,
    scenes: &'a Scenes,
    dir: &'a Path,
}

/// A run's figures.
#[derive(Debug)]
struct Figures {
    sent: u64,
    corrupted: u64,
    resets: u64,
    detected: u64,
    retried: u64,
    retries: u64,
    lost: u64,
    undetected: u64,
    reconnects: u64,
    relay: Value,
    stream: Value,
    wall: Duration,
}

fn run_faults(r: &FaultRun<'_>) -> Figures {
    let t0 = Instant::now();
    let stats = r.dir.join(format!("{}-relay.json", r.label));
    let link_stats = r.dir.join(format!("{}-stream.json", r.label));
    let seed = r.seed.to_string();
    let stats_s = stats.display().to_string();
    let mut relay_args = vec![
        "relay", "--device", r.device, "--faults", FAULTS, "--seed", &seed, "--stats", &stats_s,
    ];
    relay_args.extend(r.reset.iter().map(String::as_str));
    let relay_err = r.dir.join(format!("{}-relay.stderr", r.label));
    let (mut relay, port) = spawn_listening(&relay_args, "relay: listening on ", &relay_err);

    let inputs: Vec<&str> = (0..r.frames)
        .map(|i| r.scenes.inputs[i % r.scenes.inputs.len()].as_str())
        .collect();
    let timeout = r.timeout_ms.to_string();
    let retries = r.retries.to_string();
    let link_stats_s = link_stats.display().to_string();
    let mut args = vec![
        "stream",
        "--port",
        &port,
        "--json",
        "--verify",
        "--capacity",
        "4096",
        "--timeout-ms",
        &timeout,
        "--retries",
        &retries,
        "--link-stats",
        &link_stats_s,
    ];
    args.extend(&inputs);
    let mut child = Command::new(BIN)
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn stream");
    let lines = lines_of(child.stdout.take().unwrap());
    let mut err = child.stderr.take().unwrap();
    let err = thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    let mut stream = Guard(child);
    // Every frame takes well under a second, plus its timeouts; the whole run is bounded.
    let limit = Duration::from_secs(30)
        + r.frames as u32 * Duration::from_millis(r.timeout_ms * u64::from(r.retries + 1)) / 4;
    let mut got: Vec<Value> = Vec::new();
    while got.len() < r.frames {
        let left = limit.saturating_sub(t0.elapsed());
        let Ok(line) = lines.recv_timeout(left) else {
            break;
        };
        got.push(serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}")));
        if got.len() == r.burst {
            // The fault burst is over.
            signal(relay.0.id(), "-USR1");
        }
    }
    let status = stream.wait_for(Duration::from_secs(30), "stream after its last line");
    let stderr = err.join().unwrap();
    eprintln!("{}: {}", r.label, stderr.lines().last().unwrap_or(""));
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(
        got.len(),
        r.frames,
        "{}: one line per frame within {limit:?}; stream {status}: {stderr}",
        r.label
    );
    signal(relay.0.id(), "-TERM");
    let relay_status = relay.wait_for(Duration::from_secs(10), "relay after SIGTERM");
    assert!(relay_status.success(), "relay: {relay_status}");
    let relay_stats: Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).expect("relay stats")).unwrap();
    let stream_stats: Value =
        serde_json::from_str(&std::fs::read_to_string(&link_stats).expect("stream link stats"))
            .unwrap();
    // Exit 0, or 3 when some inputs failed (lost, or the kernel's own typed error); never 1
    // (the link failed for good) or an undetected difference.
    assert!(
        matches!(status.code(), Some(0) | Some(3)),
        "{}: stream {status}: {stderr}",
        r.label
    );

    // Every line: answered (and then the in-process answer) or lost with a reason.
    let mut undetected = 0u64;
    let mut lost = 0u64;
    let mut lost_by: BTreeMap<String, u64> = BTreeMap::new();
    let mut clean_retries = 0u64;
    for (i, g) in got.iter().enumerate() {
        let want = &r.scenes.want[i % r.scenes.want.len()];
        let kind = g["error"]["kind"].as_str().unwrap_or("");
        if g["ok"] == false && is_link_loss(kind) {
            lost += 1;
            *lost_by.entry(kind.to_string()).or_default() += 1;
            let msg = g["error"]["message"].as_str().unwrap_or("");
            assert!(
                msg.contains("attempt(s)"),
                "{}: line {i} lost without a reason (the exchange and its attempts): {g}",
                r.label
            );
            assert!(
                i < r.burst + SETTLE_FRAMES,
                "{}: line {i} lost after the fault burst: {g}",
                r.label
            );
            continue;
        }
        assert_ne!(
            kind, "not_sent",
            "{}: line {i}: the session did not recover: {g}",
            r.label
        );
        assert!(
            g["link"]["bytes_sent"].as_u64().is_some(),
            "{}: line {i} is neither an answer nor a link loss: {g}",
            r.label
        );
        if !same_answer(g, want, r.exact) {
            undetected += 1;
            eprintln!(
                "{}: line {i} ({}): UNDETECTED corruption:\n  device {g}\n  fit    {want}",
                r.label, inputs[i]
            );
        }
        if i >= r.burst + SETTLE_FRAMES {
            clean_retries += g["link"]["retries"].as_u64().unwrap_or(0);
        }
    }
    assert!(
        clean_retries <= CLEAN_RETRIES_MAX,
        "{}: {clean_retries} retries after the fault burst",
        r.label
    );
    let num = |v: &Value, k: &str| v[k].as_u64().unwrap_or_else(|| panic!("no {k} in {v}"));
    let total = &relay_stats["total"];
    let link = &stream_stats["link"];
    let f = Figures {
        sent: num(&stream_stats, "sent"),
        corrupted: num(total, "corrupted"),
        resets: num(total, "resets"),
        detected: num(link, "detected"),
        retried: num(link, "retried"),
        retries: num(link, "retries"),
        lost,
        undetected,
        reconnects: num(link, "reconnects"),
        relay: relay_stats.clone(),
        stream: stream_stats.clone(),
        wall: t0.elapsed(),
    };
    eprintln!(
        "{}: relay {}\n{}: stream {}",
        r.label, f.relay, r.label, f.stream
    );
    // The stream's own counts agree with the lines.
    assert_eq!(f.sent, r.frames as u64);
    assert_eq!(num(&stream_stats, "not_sent"), 0);
    assert_eq!(num(&stream_stats, "lost"), lost, "{}", f.stream);
    assert_eq!(
        num(&stream_stats, "answered") + lost,
        r.frames as u64,
        "{}",
        f.stream
    );
    assert_eq!(
        stream_stats["lost_by"],
        serde_json::to_value(&lost_by).unwrap(),
        "{}",
        f.stream
    );
    assert_eq!(
        num(&stream_stats, "verified"),
        num(&stream_stats, "answered")
    );
    // Undetected corruption, measured twice: against `fit` here and by `stream --verify`.
    assert_eq!(
        undetected, 0,
        "{}: corrupted results were accepted",
        r.label
    );
    assert_eq!(num(&stream_stats, "undetected"), 0, "{}", f.stream);
    // Every kind of fault happened, and was noticed.
    for dir in ["to_device", "to_host"] {
        for k in ["flip", "drop", "insert", "truncate", "garbage", "delay"] {
            assert!(
                num(&relay_stats[dir], k) > 0,
                "{}: no {k} {dir} in {}",
                r.label,
                f.relay
            );
        }
    }
    assert!(f.resets > 0, "{}: no reset: {}", r.label, f.relay);
    assert!(f.corrupted > 0 && f.detected > 0);
    // Each reset that the host noticed was followed by a new handshake.
    assert!(
        f.reconnects > 0 && f.reconnects <= f.resets,
        "{}: {} resets, {} reconnects",
        r.label,
        f.resets,
        f.reconnects
    );
    eprintln!(
        "\n{}: figures ({} frames, {} in the fault burst, seed {}, timeout {} ms, {} retries, {:.1} s)\n\
         | device | sent | corrupted (frames + resets) | detected | retried (retries) | lost | undetected |\n\
         | --- | --- | --- | --- | --- | --- | --- |\n\
         | {} | {} | {} ({} + {}) | {} | {} ({}) | {} | {} |\n",
        r.label,
        r.frames,
        r.burst,
        r.seed,
        r.timeout_ms,
        r.retries,
        f.wall.as_secs_f64(),
        r.label,
        f.sent,
        f.corrupted + f.resets,
        f.corrupted,
        f.resets,
        f.detected,
        f.retried,
        f.retries,
        f.lost,
        f.undetected
    );
    f
}

#[test]
fn device_sim_through_a_faulty_relay_accepts_no_corrupted_result() {
    let dir = scratch("link_faults_sim");
    let scenes = scenes(&dir.join("scenes"));
    let sim_err = dir.join("device-sim.stderr");
    let (sim, port) = spawn_listening(&["device-sim"], "device-sim: listening on ", &sim_err);
    let f = run_faults(&FaultRun {
        label: "device-sim",
        device: &port,
        reset: vec!["--reset-pid".into(), sim.0.id().to_string()],
        seed: 2026,
        frames: 3000,
        burst: 2900,
        timeout_ms: 250,
        retries: 2,
        exact: true,
        scenes: &scenes,
        dir: &dir,
    });
    // device-sim logs each reset it took (two signals before it looks are one reset).
    let log = std::fs::read_to_string(&sim_err).unwrap();
    let resets = log
        .lines()
        .filter(|l| l.starts_with("device-sim: reset ("))
        .count() as u64;
    assert!(
        resets >= 1 && resets <= f.resets,
        "device-sim took {resets} resets, the relay sent {}:\n{log}",
        f.resets
    );
    drop(sim);
}

#[test]
fn firmware_under_qemu_through_a_faulty_relay_accepts_no_corrupted_result() {
    let dir = scratch("link_faults_qemu");
    let scenes = scenes(&dir.join("scenes"));
    let elf = firmware_elf();
    let monitor = dir.join("monitor.sock");
    let mut qemu = Qemu::boot(&elf, dir.join("firmware.log"), Some(&monitor), 600);
    let f = run_faults(&FaultRun {
        label: "qemu",
        device: &qemu.pty.clone(),
        reset: vec!["--reset-qemu".into(), monitor.display().to_string()],
        seed: 7,
        frames: 300,
        burst: 270,
        timeout_ms: 1500,
        retries: 2,
        exact: false,
        scenes: &scenes,
        dir: &dir,
    });
    // The resets rebooted the firmware: its boot banner more than once (two resets during one
    // boot are one reboot), and no fault in the log.
    qemu.wait_for_log("serve: USART1", 2, Duration::from_secs(10));
    let log = qemu.log_text();
    let boots = log.matches("serve: USART1").count() as u64;
    assert!(
        boots <= 1 + f.resets,
        "{boots} boots for {} resets:\n{log}",
        f.resets
    );
    for bad in ["panic", "HardFault"] {
        assert!(!log.contains(bad), "`{bad}` in the firmware log:\n{log}");
    }
    eprintln!(
        "qemu: the firmware booted {boots} times ({} resets sent)",
        f.resets
    );
}
