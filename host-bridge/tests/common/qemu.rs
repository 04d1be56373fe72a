//! The firmware under QEMU for the end-to-end tests: the ELF (given or built), QEMU booted in
//! `serve` mode with USART1 on a pty, optionally with its monitor on a Unix socket (for
//! `system_reset`), and every process bounded and ended when the handle drops.
//!
//! Needs `qemu-system-arm`, `defmt-print`, `timeout` and `stdbuf`; anything missing is a loud
//! failure naming the command that installs it.

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use super::Guard;

const FIRMWARE_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../firmware-example");
const ELF_IN_TARGET: &str = "thumbv7em-none-eabihf/release/mouthpose-firmware-example";
/// Building the firmware from scratch (dependencies included) on 2 cores takes about a minute.
const BUILD_LIMIT: Duration = Duration::from_secs(900);
/// Boot to `serve: USART1` (the self-test runs first).
const BOOT_LIMIT: Duration = Duration::from_secs(60);

/// `name` on `PATH`, or panics with how to install it.
pub fn require_tool(name: &str, install: &str) -> PathBuf {
    find_on_path(name)
        .unwrap_or_else(|| panic!("`{name}` not found on PATH; install it with: {install}"))
}

fn find_on_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// `defmt-print`: `DEFMT_PRINT`, on `PATH`, or in `~/.cargo/bin`.
pub fn defmt_print() -> PathBuf {
    if let Some(p) = std::env::var_os("DEFMT_PRINT") {
        let p = PathBuf::from(p);
        assert!(p.is_file(), "DEFMT_PRINT={} does not exist", p.display());
        return p;
    }
    if let Some(p) = find_on_path("defmt-print") {
        return p;
    }
    let home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cargo")));
    if let Some(p) = home
        .map(|h| h.join("bin/defmt-print"))
        .filter(|p| p.is_file())
    {
        return p;
    }
    panic!("defmt-print not found (PATH, ~/.cargo/bin, DEFMT_PRINT); install it with: cargo install defmt-print --locked")
}

/// The firmware ELF: `MOUTHPOSE_FIRMWARE_ELF`, or `cargo build --release --locked` in
/// `firmware-example/` (a no-op when it is up to date), bounded by [`BUILD_LIMIT`].
pub fn firmware_elf() -> PathBuf {
    if let Some(p) = std::env::var_os("MOUTHPOSE_FIRMWARE_ELF") {
        let p = PathBuf::from(p);
        assert!(
            p.is_file(),
            "MOUTHPOSE_FIRMWARE_ELF={} does not exist (build it with `cargo build --release` in firmware-example/)",
            p.display()
        );
        return p;
    }
    let dir = Path::new(FIRMWARE_DIR)
        .canonicalize()
        .expect("firmware-example/ exists");
    let target_dir = dir.join("target");
    let timeout = require_tool("timeout", "apt-get install -y coreutils");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(timeout);
    cmd.arg("-k")
        .arg("10")
        .arg(BUILD_LIMIT.as_secs().to_string())
        .arg(cargo)
        .args(["build", "--release", "--locked", "--target-dir"])
        .arg(&target_dir)
        .current_dir(&dir)
        // The host build's settings must not leak into the thumbv7em build; the default grid.
        .env_remove("CARGO_TARGET_DIR")
        .env_remove("CARGO_BUILD_TARGET_DIR")
        .env_remove("CARGO_BUILD_TARGET")
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .env_remove("CARGO_BUILD_RUSTFLAGS")
        .env_remove("MOUTHPOSE_FW_GRID_CELLS")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    eprintln!(
        "building the firmware (cargo build --release --locked in {})",
        dir.display()
    );
    let mut child = cmd.spawn().expect("cannot start the firmware build");
    let mut err = child.stderr.take().expect("stderr");
    let err = thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    let mut guard = Guard(child);
    let status = guard.wait_for(BUILD_LIMIT + Duration::from_secs(30), "firmware build");
    let stderr = err.join().unwrap_or_default();
    assert!(
        status.success(),
        "the firmware build failed ({status}; 124 = timed out); needs `rustup target add thumbv7em-none-eabihf`:\n{stderr}"
    );
    let elf = target_dir.join(ELF_IN_TARGET);
    assert!(
        elf.is_file(),
        "the firmware build succeeded but {} is missing",
        elf.display()
    );
    elf
}

/// The firmware under QEMU in `serve` mode with its UART on a pty. Dropping it ends QEMU's
/// whole process group (`timeout` and QEMU) and the log decoder.
pub struct Qemu {
    pgid: u32,
    qemu: Option<Child>,
    decoder: Option<Child>,
    copier: Option<thread::JoinHandle<()>>,
    /// USART1's pty.
    pub pty: String,
    /// The decoded defmt log.
    pub log: PathBuf,
}

impl Qemu {
    /// Boots `elf` (at most `limit_s` seconds of QEMU in all), waits for `serve: USART1`;
    /// `monitor`: QEMU's monitor on this Unix socket (`-monitor unix:PATH,server,nowait`).
    pub fn boot(elf: &Path, log: PathBuf, monitor: Option<&Path>, limit_s: u32) -> Qemu {
        let qemu = require_tool(
            "qemu-system-arm",
            "apt-get update && apt-get install -y qemu-system-arm",
        );
        let stdbuf = require_tool("stdbuf", "apt-get install -y coreutils");
        require_tool("timeout", "apt-get install -y coreutils");
        let decoder_bin = defmt_print();
        let monitor = match monitor {
            Some(p) => {
                let _ = std::fs::remove_file(p);
                format!("unix:{},server,nowait", p.display())
            }
            None => "none".to_string(),
        };
        let semihosting = "enable=on,target=native,arg=mouthpose-firmware-example,arg=serve";
        let mut child = Command::new(stdbuf)
            .arg("-oL")
            .args(["timeout", "-k", "5", &limit_s.to_string()])
            .arg(qemu)
            .args([
                "-machine",
                "netduinoplus2",
                "-nographic",
                "-monitor",
                &monitor,
            ])
            .args(["-icount", "shift=0", "-semihosting-config", semihosting])
            .args(["-serial", "pty", "-kernel"])
            .arg(elf)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .process_group(0)
            .spawn()
            .expect("cannot start QEMU");
        let pgid = child.id();
        let stdout = child.stdout.take().expect("QEMU stdout");
        let mut decoder = Command::new(decoder_bin)
            .arg("-e")
            .arg(elf)
            .stdin(Stdio::piped())
            .stdout(File::create(&log).expect("create the log file"))
            .stderr(Stdio::inherit())
            .spawn()
            .expect("cannot start defmt-print");
        let decoder_in = decoder.stdin.take().expect("defmt-print stdin");
        let (tx, rx) = mpsc::channel();
        let copier = thread::spawn(move || copy_log(stdout, decoder_in, tx));
        let mut q = Qemu {
            pgid,
            qemu: Some(child),
            decoder: Some(decoder),
            copier: Some(copier),
            pty: String::new(),
            log,
        };
        let line = rx
            .recv_timeout(Duration::from_secs(30))
            .unwrap_or_else(|_| {
                panic!("QEMU printed no `char device redirected to` line within 30 s")
            });
        q.pty = line
            .split("redirected to ")
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .unwrap_or_else(|| panic!("unexpected first line from QEMU: {line:?}"))
            .to_string();
        assert!(Path::new(&q.pty).exists(), "{} does not exist", q.pty);
        q.wait_for_log("serve: USART1", 1, BOOT_LIMIT);
        q
    }

    /// Waits until the decoded log has `count` lines containing `needle`.
    pub fn wait_for_log(&mut self, needle: &str, count: usize, limit: Duration) {
        let t0 = Instant::now();
        loop {
            if self.log_text().matches(needle).count() >= count {
                return;
            }
            if let Some(s) = self.qemu.as_mut().and_then(|c| c.try_wait().ok().flatten()) {
                panic!(
                    "QEMU exited ({s}) before `{needle}`; log:\n{}",
                    self.log_text()
                );
            }
            assert!(
                t0.elapsed() < limit,
                "no `{needle}` (x{count}) in the firmware log after {limit:?}; log:\n{}",
                self.log_text()
            );
            thread::sleep(Duration::from_millis(50));
        }
    }

    /// The decoded log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    fn signal_group(&self, signal: &str) {
        let _ = Command::new("kill")
            .args([signal, "--", &format!("-{}", self.pgid)])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
    }
}

impl Drop for Qemu {
    fn drop(&mut self) {
        if let Some(mut child) = self.qemu.take() {
            self.signal_group("-TERM");
            let t0 = Instant::now();
            while child.try_wait().ok().flatten().is_none() && t0.elapsed() < Duration::from_secs(5)
            {
                thread::sleep(Duration::from_millis(20));
            }
            self.signal_group("-KILL");
            let _ = child.kill();
            let _ = child.wait();
        }
        if let Some(c) = self.copier.take() {
            let _ = c.join();
        }
        if let Some(mut d) = self.decoder.take() {
            let t0 = Instant::now();
            while d.try_wait().ok().flatten().is_none() && t0.elapsed() < Duration::from_secs(5) {
                thread::sleep(Duration::from_millis(20));
            }
            let _ = d.kill();
            let _ = d.wait();
        }
    }
}

/// QEMU's stdout: the first line (the pty) to `first`, the rest (the defmt stream) to
/// defmt-print.
fn copy_log(stdout: impl Read, mut decoder: ChildStdin, first: mpsc::Sender<String>) {
    let mut reader = BufReader::new(stdout);
    let mut line = String::new();
    if reader.read_line(&mut line).is_err() {
        return;
    }
    let _ = first.send(line.trim_end().to_string());
    let mut buf = [0u8; 4096];
    loop {
        match reader.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                if decoder.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
        }
    }
}
