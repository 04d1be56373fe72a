//! Hostile files and arguments (issue "Reliability"): every case runs the real binary on a file
//! written into a scratch directory and checks the exit status, that the message names the
//! file and the problem, and that nothing panicked. `docs/RELIABILITY.md` has the table of
//! these cases; each row names its test here.
//!
//! Exit statuses (`src/main.rs`): 0 every input estimated; 3 some inputs failed (each reported,
//! `fit` and `stream`); 1 a fatal error (nothing to read, a link that cannot be opened, `eval`
//! without scenes); 2 arguments that do not parse (clap, including the kernel options'
//! ranges, checked while parsing: `commands/options.rs`).

mod common;

use std::ffi::OsString;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::thread;
use std::time::Duration;

use common::Guard;
use mouthpose::io::{self, DepthImage, MaskImage, PlyFormat};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_mouthpose");
/// Longest any case may take; a hang is a failure, not a stuck test run.
const COMMAND_LIMIT: Duration = Duration::from_secs(60);
/// Exit status of `fit` when some inputs failed.
const SOME_FAILED: i32 = 3;
/// Exit status of a fatal error.
const FATAL: i32 = 1;
/// Exit status of arguments that do not parse.
const USAGE: i32 = 2;

// ---------------------------------------------------------------------------------------------
// Scaffolding
// ---------------------------------------------------------------------------------------------

/// A scratch directory, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!(
            "mouthpose-hostile-{}-{n}-{name}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create scratch directory");
        Scratch(dir)
    }
    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
    fn file(&self, name: &str, bytes: &[u8]) -> PathBuf {
        let p = self.path(name);
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d).expect("create parent");
        }
        std::fs::write(&p, bytes).expect("write scratch file");
        p
    }
    /// A copy of the bundled sample scene `name` (depth, mask, intrinsics, cloud; no truth).
    fn scene(&self, name: &str) -> PathBuf {
        let src = sample(name);
        let dst = self.path(name);
        std::fs::create_dir_all(&dst).expect("create scene directory");
        for f in ["depth.png", "mask.png", "intrinsics.json", "cloud.ply"] {
            std::fs::copy(src.join(f), dst.join(f)).expect("copy sample file");
        }
        dst
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../samples")
        .join(name)
}

/// What one run of the binary said.
struct Run {
    args: Vec<OsString>,
    status: ExitStatus,
    stdout: String,
    stderr: String,
}

impl Run {
    fn code(&self) -> Option<i32> {
        self.status.code()
    }
    /// stdout and stderr together, for "the message says".
    fn text(&self) -> String {
        format!("{}\n{}", self.stdout, self.stderr)
    }
    fn json_lines(&self) -> Vec<Value> {
        self.stdout
            .lines()
            .map(|l| {
                serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}\n{}", self.stderr))
            })
            .collect()
    }
    /// Asserts the exit status and that no panic or abort happened.
    fn expect_status(&self, code: i32) -> &Self {
        assert!(
            !self.stderr.contains("panicked") && !self.stderr.contains("RUST_BACKTRACE"),
            "mouthpose {:?} panicked:\n{}",
            self.args,
            self.stderr
        );
        assert_eq!(
            self.code(),
            Some(code),
            "mouthpose {:?}: exit status\nstdout:\n{}\nstderr:\n{}",
            self.args,
            self.stdout,
            self.stderr
        );
        self
    }
    /// Asserts that the output holds every one of `needles`.
    fn says(&self, needles: &[&str]) -> &Self {
        let text = self.text();
        for n in needles {
            assert!(
                text.contains(n),
                "mouthpose {:?}: expected {n:?} in the output:\n{text}",
                self.args
            );
        }
        self
    }
}

/// Runs the binary, bounded by [`COMMAND_LIMIT`].
fn mouthpose<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Run {
    let args: Vec<OsString> = args.iter().map(|a| a.as_ref().to_owned()).collect();
    let mut child = Command::new(BIN)
        .args(&args)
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
        args,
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

/// `fit --json INPUT...`: one input that must fail as a whole-input failure (exit 3) whose JSON
/// error is of `kind` and whose message holds each of `needles`. Returns the message.
fn fit_fails(inputs: &[&Path], extra: &[&str], kind: &str, needles: &[&str]) -> String {
    let mut args: Vec<OsString> = vec!["fit".into(), "--json".into()];
    args.extend(extra.iter().map(OsString::from));
    args.extend(inputs.iter().map(|p| p.as_os_str().to_owned()));
    let run = mouthpose(&args);
    run.expect_status(SOME_FAILED);
    let lines = run.json_lines();
    assert_eq!(lines.len(), 1, "one JSON line per input: {}", run.stdout);
    let line = &lines[0];
    assert_eq!(line["ok"], false, "{line}");
    assert_eq!(line["error"]["kind"], kind, "{line}");
    let message = line["error"]["message"]
        .as_str()
        .expect("message")
        .to_owned();
    for n in needles {
        assert!(message.contains(n), "expected {n:?} in {message:?}");
    }
    assert!(
        run.stderr.contains("1 of 1 inputs failed"),
        "{}",
        run.stderr
    );
    message
}

/// `fit --json` with a depth frame given by `--depth --mask --intrinsics`.
fn fit_frame_fails(frame: [&Path; 3], kind: &str, needles: &[&str]) -> String {
    let [d, m, k] = frame.map(|p| p.to_str().expect("utf-8 path").to_owned());
    let args = ["--depth", &d, "--mask", &m, "--intrinsics", &k];
    fit_fails(&[], &args, kind, needles)
}

/// `fit --json` on inputs that must all be estimated: the JSON lines.
fn fit_ok(inputs: &[&Path], extra: &[&str]) -> Vec<Value> {
    let mut args: Vec<OsString> = vec!["fit".into(), "--json".into()];
    args.extend(extra.iter().map(OsString::from));
    args.extend(inputs.iter().map(|p| p.as_os_str().to_owned()));
    let run = mouthpose(&args);
    run.expect_status(0);
    let lines = run.json_lines();
    for l in &lines {
        assert_eq!(l["ok"], true, "{l}");
    }
    lines
}

fn ply_header(n: usize, format: &str) -> String {
    format!(
        "ply\nformat {format} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n\
         property float z\nend_header\n"
    )
}

fn le_body(points: &[[f32; 3]]) -> Vec<u8> {
    points
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect()
}

fn sample_cloud() -> Vec<[f32; 3]> {
    io::read_ply(&sample("open_none_0000").join("cloud.ply")).expect("sample cloud")
}

/// Encodes raw PNG samples of any kind through the `png` crate.
fn png_bytes(w: u32, h: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, w, h);
        e.set_color(color);
        e.set_depth(depth);
        let mut wr = e.write_header().expect("png header");
        wr.write_image_data(data).expect("png data");
        wr.finish().expect("png finish");
    }
    out
}

/// The sample scene's intrinsics JSON with `from` replaced by `to` (which must occur).
fn intrinsics_with(scene: &Path, from: &str, to: &str) -> Vec<u8> {
    let text = std::fs::read_to_string(scene.join("intrinsics.json")).expect("intrinsics");
    assert!(text.contains(from), "{from:?} not in {text}");
    text.replacen(from, to, 1).into_bytes()
}

fn frame(scene: &Path) -> [PathBuf; 3] {
    ["depth.png", "mask.png", "intrinsics.json"].map(|f| scene.join(f))
}

// ---------------------------------------------------------------------------------------------
// PLY
// ---------------------------------------------------------------------------------------------

#[test]
fn ply_garbage_is_not_a_ply_file() {
    let s = Scratch::new("ply-garbage");
    let bytes: Vec<u8> = (0..5000u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 11) as u8)
        .collect();
    let p = s.file("garbage.ply", &bytes);
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "not a PLY file"],
    );
}

#[test]
fn ply_empty_file_is_not_a_ply_file() {
    let s = Scratch::new("ply-empty-file");
    let p = s.file("empty.ply", b"");
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "not a PLY file"],
    );
}

#[test]
fn ply_truncated_header_has_no_end_header() {
    let s = Scratch::new("ply-trunc-header");
    // Cut after a whole line ...
    let text = ply_header(3, "ascii");
    let cut = text.len() - "property float z\nend_header\n".len();
    let p = s.file("cut.ply", &text.as_bytes()[..cut]);
    fit_fails(
        &[&p],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "no 'end_header' line before the end of the file",
        ],
    );
    // ... or within one: the half line is named.
    let p = s.file("cut-mid.ply", &text.as_bytes()[..cut - 3]);
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "malformed header: line 5"],
    );
}

#[test]
fn ply_truncated_binary_body_says_how_many_vertices_arrived() {
    let s = Scratch::new("ply-trunc-body");
    let cloud = sample_cloud();
    let mut bytes = ply_header(cloud.len(), "binary_little_endian").into_bytes();
    let body = le_body(&cloud);
    bytes.extend_from_slice(&body[..body.len() / 2 + 5]);
    let p = s.file("cut.ply", &bytes);
    let expected = format!(
        "truncated binary body: expected {} vertices, got {}",
        cloud.len(),
        cloud.len() / 2
    );
    fit_fails(&[&p], &[], "input", &[&p.display().to_string(), &expected]);
}

#[test]
fn ply_without_a_z_property_names_the_missing_axis() {
    let s = Scratch::new("ply-no-z");
    let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
                property float intensity\nend_header\n1 2 3\n4 5 6\n";
    let p = s.file("xy.ply", text.as_bytes());
    fit_fails(
        &[&p],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "vertex element has no 'z' property",
        ],
    );
}

#[test]
fn ply_without_a_vertex_element_is_refused() {
    let s = Scratch::new("ply-no-vertex");
    let text = "ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n";
    let p = s.file("faces.ply", text.as_bytes());
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "no 'vertex' element"],
    );
}

#[test]
fn ply_header_count_larger_than_the_body_is_truncation() {
    let s = Scratch::new("ply-count-large");
    let text = ply_header(5, "ascii") + "1 2 300\n4 5 300\n";
    let p = s.file("lie.ply", text.as_bytes());
    fit_fails(
        &[&p],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "truncated ASCII body: expected 5 vertices, got 2",
        ],
    );
}

#[test]
fn ply_header_count_smaller_than_the_body_is_refused() {
    let s = Scratch::new("ply-count-small");
    let text = ply_header(1, "ascii") + "1 2 300\n4 5 300\n";
    let p = s.file("lie.ply", text.as_bytes());
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "data after the last element"],
    );
    let cloud = sample_cloud();
    let mut bytes = ply_header(cloud.len() - 10, "binary_little_endian").into_bytes();
    bytes.extend(le_body(&cloud));
    let p = s.file("lie.bin.ply", &bytes);
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "120 bytes after the last element"],
    );
}

#[test]
fn ply_with_the_wrong_endianness_flag_is_reported_as_byte_swapped() {
    let s = Scratch::new("ply-endian");
    let cloud = sample_cloud();
    let mut bytes = ply_header(cloud.len(), "binary_big_endian").into_bytes();
    bytes.extend(le_body(&cloud));
    let p = s.file("swapped.ply", &bytes);
    fit_fails(
        &[&p],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "the coordinates look byte-swapped",
            "read as binary_big_endian (the header's format)",
            "is the header's 'format' line wrong?",
        ],
    );
}

#[test]
fn ply_value_that_is_not_a_number_names_the_line() {
    let s = Scratch::new("ply-nan-text");
    let text = ply_header(2, "ascii") + "1 2 300\n4 five 300\n";
    let p = s.file("text.ply", text.as_bytes());
    fit_fails(
        &[&p],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "line 9 (vertex 1): 'five' for 'y' is not a number",
        ],
    );
}

#[test]
fn ply_unknown_format_and_version_are_named() {
    let s = Scratch::new("ply-format");
    let p = s.file("utf8.ply", ply_header(0, "utf8").as_bytes());
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "unknown format 'utf8'"],
    );
    let text = ply_header(0, "ascii").replace("ascii 1.0", "ascii 2.0");
    let p = s.file("v2.ply", text.as_bytes());
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "unsupported PLY version '2.0'"],
    );
}

#[test]
fn ply_with_no_vertices_holds_no_points() {
    let s = Scratch::new("ply-zero");
    let p = s.path("none.ply");
    io::write_ply(&p, &[], PlyFormat::BinaryLittleEndian).unwrap();
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "holds no points"],
    );
}

#[test]
fn ply_with_only_nan_coordinates_says_so() {
    let s = Scratch::new("ply-all-nan");
    let p = s.file(
        "nan.ply",
        (ply_header(50, "ascii") + &"nan nan nan\n".repeat(50)).as_bytes(),
    );
    fit_fails(
        &[&p],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "all 50 points have NaN or infinite coordinates",
        ],
    );
}

#[test]
fn ply_with_some_nan_coordinates_is_estimated_and_they_are_counted() {
    let s = Scratch::new("ply-some-nan");
    let mut cloud = sample_cloud();
    let n = cloud.len();
    cloud.extend([
        [f32::NAN, 0.0, 300.0],
        [1.0, f32::INFINITY, 300.0],
        [f32::NAN; 3],
    ]);
    let p = s.path("some-nan.ply");
    io::write_ply(&p, &cloud, PlyFormat::Ascii).unwrap();
    let lines = fit_ok(&[&p], &[]);
    assert_eq!(lines[0]["points"]["input"], n + 3);
    assert_eq!(lines[0]["points"]["valid"], n);
}

#[test]
fn ply_empty_element_with_a_huge_count_does_not_hang() {
    let s = Scratch::new("ply-zero-width");
    let cloud = sample_cloud();
    let header = format!(
        "ply\nformat binary_little_endian 1.0\nelement junk 18446744073709551615\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        cloud.len()
    );
    let mut bytes = header.into_bytes();
    bytes.extend(le_body(&cloud));
    let p = s.file("junk.ply", &bytes);
    // Was an endless loop over 2^64 - 1 empty records (found by this test).
    let lines = fit_ok(&[&p], &[]);
    assert_eq!(lines[0]["points"]["input"], cloud.len());
}

#[test]
fn ply_declaring_more_vertices_than_any_cloud_is_refused_before_reading() {
    let s = Scratch::new("ply-huge-count");
    let p = s.file(
        "huge.ply",
        ply_header(1_000_000_000_000, "binary_little_endian").as_bytes(),
    );
    fit_fails(
        &[&p],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "header declares 1000000000000 vertices, more than the 16777216",
        ],
    );
    let p = s.file(
        "overflow.ply",
        ply_header(0, "ascii")
            .replace("vertex 0", "vertex 99999999999999999999999")
            .as_bytes(),
    );
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "not a whole number"],
    );
}

#[test]
fn ply_in_metres_is_refused_with_a_unit_hint() {
    let s = Scratch::new("ply-metres");
    let metres: Vec<[f32; 3]> = sample_cloud()
        .iter()
        .map(|p| p.map(|v| v / 1000.0))
        .collect();
    let p = s.path("metres.ply");
    io::write_ply(&p, &metres, PlyFormat::BinaryLittleEndian).unwrap();
    fit_fails(
        &[&p],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "lie within 10 mm of the camera",
            "millimetres",
            "metres?",
        ],
    );
}

#[test]
fn ply_behind_the_camera_is_refused() {
    let s = Scratch::new("ply-behind");
    let flipped: Vec<[f32; 3]> = sample_cloud().iter().map(|p| [p[0], p[1], -p[2]]).collect();
    let p = s.path("behind.ply");
    io::write_ply(&p, &flipped, PlyFormat::BinaryLittleEndian).unwrap();
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "behind the camera"],
    );
}

#[test]
fn ply_kilometres_away_is_refused() {
    let s = Scratch::new("ply-far");
    let far: Vec<[f32; 3]> = sample_cloud()
        .iter()
        .map(|p| p.map(|v| v * 1.0e4))
        .collect();
    let p = s.path("far.ply");
    io::write_ply(&p, &far, PlyFormat::BinaryLittleEndian).unwrap();
    fit_fails(
        &[&p],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "farther than 10 m from the camera",
        ],
    );
}

#[test]
fn ply_that_is_a_directory_is_read_as_an_empty_scene_directory() {
    let s = Scratch::new("ply-dir");
    let d = s.path("cloud.ply");
    std::fs::create_dir_all(&d).unwrap();
    fit_fails(
        &[&d],
        &[],
        "input",
        &[
            &d.display().to_string(),
            "directory holds neither cloud.ply nor depth.png",
        ],
    );
}

// ---------------------------------------------------------------------------------------------
// PNG
// ---------------------------------------------------------------------------------------------

#[test]
fn depth_png_garbage_is_a_png_error() {
    let s = Scratch::new("png-garbage");
    let scene = s.scene("open_none_0000");
    let p = s.file(
        "open_none_0000/depth.png",
        b"this is not a PNG at all, just text",
    );
    fit_fails(
        &[&scene],
        &[],
        "input",
        &[&p.display().to_string(), "PNG: "],
    );
}

#[test]
fn depth_png_truncated_is_a_png_error() {
    let s = Scratch::new("png-trunc");
    let scene = s.scene("open_none_0000");
    let p = scene.join("depth.png");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
    fit_fails(
        &[&scene],
        &[],
        "input",
        &[&p.display().to_string(), "PNG: "],
    );
}

#[test]
fn depth_png_of_8_bits_is_a_visualisation_not_depth() {
    let s = Scratch::new("png-8bit");
    let scene = s.scene("open_none_0000");
    let bytes = png_bytes(
        848,
        480,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &vec![7u8; 848 * 480],
    );
    let p = s.file("open_none_0000/depth.png", &bytes);
    fit_fails(
        &[&scene],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "depth PNG must be 16-bit grayscale, found 8-bit grayscale",
        ],
    );
}

#[test]
fn depth_png_in_colour_is_a_colourised_map_not_depth() {
    let s = Scratch::new("png-rgb");
    let scene = s.scene("open_none_0000");
    let bytes = png_bytes(
        848,
        480,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &vec![7u8; 3 * 848 * 480],
    );
    let p = s.file("open_none_0000/depth.png", &bytes);
    fit_fails(
        &[&scene],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "found 8-bit RGB (a colourised depth map?",
        ],
    );
}

#[test]
fn depth_png_claiming_a_giant_size_is_refused_before_allocating() {
    let s = Scratch::new("png-giant");
    let scene = s.scene("open_none_0000");
    // A real 16-bit header for 60000 x 60000 px (7.2 GB decoded) over a few bytes of data.
    let mut bytes = png_bytes(
        1,
        1,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &[0, 0],
    );
    bytes[16..24].copy_from_slice(&[0, 0, 0xEA, 0x60, 0, 0, 0xEA, 0x60]);
    let crc = crc32(&bytes[12..29]);
    bytes[29..33].copy_from_slice(&crc.to_be_bytes());
    let p = s.file("open_none_0000/depth.png", &bytes);
    fit_fails(
        &[&scene],
        &[],
        "input",
        &[&p.display().to_string(), "60000x60000 px is too large"],
    );
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

#[test]
fn mask_png_truncated_is_a_png_error() {
    let s = Scratch::new("mask-trunc");
    let scene = s.scene("open_none_0000");
    let p = scene.join("mask.png");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 30]).unwrap();
    fit_fails(
        &[&scene],
        &[],
        "input",
        &[&p.display().to_string(), "PNG: "],
    );
}

#[test]
fn mask_png_of_other_kinds_is_accepted() {
    // 16-bit, RGBA and 1-bit masks of the same mouth read as the 8-bit one.
    let s = Scratch::new("mask-kinds");
    let scene = s.scene("open_none_0000");
    let reference = fit_ok(&[&scene], &[]);
    let mask = io::read_mask_png(&scene.join("mask.png")).unwrap();
    let on = |m: &u8| *m != 0;
    let wide: Vec<u8> = mask
        .data
        .iter()
        .flat_map(|m| if on(m) { [0, 1] } else { [0, 0] })
        .collect();
    let rgba: Vec<u8> = mask
        .data
        .iter()
        .flat_map(|m| if on(m) { [0, 9, 0, 0] } else { [0, 0, 0, 255] })
        .collect();
    let bits: Vec<u8> = mask
        .data
        .chunks(848)
        .flat_map(|row| {
            row.chunks(8)
                .map(|b| {
                    b.iter()
                        .enumerate()
                        .fold(0u8, |acc, (i, m)| acc | (u8::from(on(m)) << (7 - i)))
                })
                .collect::<Vec<_>>()
        })
        .collect();
    for (name, bytes) in [
        (
            "16",
            png_bytes(
                848,
                480,
                png::ColorType::Grayscale,
                png::BitDepth::Sixteen,
                &wide,
            ),
        ),
        (
            "rgba",
            png_bytes(848, 480, png::ColorType::Rgba, png::BitDepth::Eight, &rgba),
        ),
        (
            "1",
            png_bytes(
                848,
                480,
                png::ColorType::Grayscale,
                png::BitDepth::One,
                &bits,
            ),
        ),
    ] {
        s.file("open_none_0000/mask.png", &bytes);
        let got = fit_ok(&[&scene], &[]);
        assert_eq!(got[0]["normal"], reference[0]["normal"], "{name}-bit mask");
        assert_eq!(got[0]["points"], reference[0]["points"], "{name}-bit mask");
    }
}

#[test]
fn depth_and_mask_of_different_sizes_name_both_files() {
    let s = Scratch::new("png-sizes");
    let scene = s.scene("open_none_0000");
    let small = MaskImage {
        width: 424,
        height: 240,
        data: vec![255; 424 * 240],
    };
    let m = scene.join("mask.png");
    io::write_mask_png(&m, &small).unwrap();
    let d = scene.join("depth.png");
    fit_fails(
        &[&scene],
        &[],
        "input",
        &[
            &d.display().to_string(),
            &format!(
                "depth image is 848x480 px but mask {} is 424x240 px",
                m.display()
            ),
        ],
    );
}

#[test]
fn an_empty_mask_marks_no_mouth() {
    let s = Scratch::new("mask-empty");
    let scene = s.scene("open_none_0000");
    let m = scene.join("mask.png");
    io::write_mask_png(
        &m,
        &MaskImage {
            width: 848,
            height: 480,
            data: vec![0; 848 * 480],
        },
    )
    .unwrap();
    fit_fails(
        &[&scene],
        &[],
        "input",
        &[&m.display().to_string(), "the mask marks no pixel as mouth"],
    );
}

#[test]
fn a_mask_over_missing_depth_has_no_measurement() {
    let s = Scratch::new("mask-no-depth");
    let scene = s.scene("open_none_0000");
    let d = scene.join("depth.png");
    io::write_depth_png(
        &d,
        &DepthImage {
            width: 848,
            height: 480,
            data: vec![0; 848 * 480],
        },
    )
    .unwrap();
    fit_fails(
        &[&scene],
        &[],
        "input",
        &[
            &d.display().to_string(),
            "mouth pixels of",
            "has a depth measurement",
        ],
    );
}

#[test]
fn a_png_given_as_input_asks_for_the_frame_options() {
    let p = sample("open_none_0000").join("depth.png");
    fit_fails(
        &[&p],
        &[],
        "input",
        &[
            &p.display().to_string(),
            "--depth D.png --mask M.png --intrinsics I.json",
        ],
    );
}

// ---------------------------------------------------------------------------------------------
// Intrinsics JSON
// ---------------------------------------------------------------------------------------------

/// Writes `bytes` as the scene's intrinsics.json and runs the frame; must fail.
fn with_intrinsics(name: &str, edit: impl FnOnce(&Path) -> Vec<u8>, needles: &[&str]) -> String {
    let s = Scratch::new(name);
    let scene = s.scene("open_none_0000");
    let k = scene.join("intrinsics.json");
    let bytes = edit(&scene);
    std::fs::write(&k, bytes).unwrap();
    let mut all = vec![k.display().to_string()];
    all.extend(needles.iter().map(|n| n.to_string()));
    let refs: Vec<&str> = all.iter().map(String::as_str).collect();
    let [d, m, k] = frame(&scene);
    fit_frame_fails([&d, &m, &k], "input", &refs)
}

#[test]
fn intrinsics_garbage_is_a_json_error() {
    with_intrinsics("k-garbage", |_| b"\x00\x01 not json".to_vec(), &["JSON: "]);
}

#[test]
fn intrinsics_truncated_is_a_json_error() {
    let msg = with_intrinsics(
        "k-trunc",
        |sc| std::fs::read(sc.join("intrinsics.json")).unwrap()[..40].to_vec(),
        &["JSON: ", "EOF"],
    );
    // serde's message once, not twice (the error chain printed it again).
    assert_eq!(msg.matches("EOF while parsing").count(), 1, "{msg}");
}

#[test]
fn intrinsics_missing_field_is_named() {
    with_intrinsics(
        "k-missing",
        |sc| intrinsics_with(sc, "\"fy\": 428.706,", ""),
        &["missing field `fy`"],
    );
}

#[test]
fn intrinsics_without_depth_scale_is_refused() {
    with_intrinsics(
        "k-no-scale",
        |sc| intrinsics_with(sc, ",\n  \"depth_scale\": 0.0001", ""),
        &["missing field `depth_scale`"],
    );
}

#[test]
fn intrinsics_string_for_a_number_is_a_type_error() {
    with_intrinsics(
        "k-string",
        |sc| intrinsics_with(sc, "428.132", "\"428.132\""),
        &["invalid type: string"],
    );
}

#[test]
fn intrinsics_with_extra_fields_are_accepted() {
    let s = Scratch::new("k-extra");
    let scene = s.scene("open_none_0000");
    let reference = fit_ok(&[&scene], &[]);
    let bytes = intrinsics_with(
        &scene,
        "{",
        "{\"model\": \"Brown Conrady\", \"coeffs\": [0, 0, 0, 0, 0], \"serial\": \"123\",",
    );
    std::fs::write(scene.join("intrinsics.json"), bytes).unwrap();
    let got = fit_ok(&[&scene], &[]);
    assert_eq!(got[0]["normal"], reference[0]["normal"]);
}

#[test]
fn intrinsics_zero_focal_length_is_refused() {
    with_intrinsics(
        "k-fx0",
        |sc| intrinsics_with(sc, "428.132", "0"),
        &["invalid intrinsics: focal length must be finite and > 0 px"],
    );
}

#[test]
fn intrinsics_negative_focal_length_is_refused() {
    with_intrinsics(
        "k-fy-neg",
        |sc| intrinsics_with(sc, "428.706", "-428.706"),
        &["invalid intrinsics: focal length"],
    );
}

#[test]
fn intrinsics_focal_length_beyond_f32_is_refused() {
    with_intrinsics(
        "k-fx-huge",
        |sc| intrinsics_with(sc, "428.132", "1e300"),
        &["invalid intrinsics: focal length"],
    );
    with_intrinsics(
        "k-fx-inf",
        |sc| intrinsics_with(sc, "428.132", "1e999"),
        &["JSON: number out of range"],
    );
}

#[test]
fn intrinsics_tiny_focal_length_throws_every_point_kilometres_away() {
    with_intrinsics(
        "k-fx-tiny",
        |sc| intrinsics_with(sc, "428.132", "1e-9"),
        &["farther than 10 m", "depth_scale and the focal lengths"],
    );
}

#[test]
fn intrinsics_depth_scale_zero_or_negative_is_refused() {
    with_intrinsics(
        "k-ds0",
        |sc| intrinsics_with(sc, "0.0001", "0"),
        &["invalid intrinsics: depth unit must be finite and > 0 mm"],
    );
    with_intrinsics(
        "k-ds-neg",
        |sc| intrinsics_with(sc, "0.0001", "-0.0001"),
        &["invalid intrinsics: depth unit"],
    );
}

#[test]
fn intrinsics_depth_scale_in_the_wrong_unit_is_caught() {
    // 1 m per count (a scale given in mm per count?): the mouth lands 200 m away.
    with_intrinsics(
        "k-ds-big",
        |sc| intrinsics_with(sc, "0.0001", "1.0"),
        &["farther than 10 m", "depth_scale"],
    );
    // 1e-9 m per count: the mouth sits 0.002 mm from the lens.
    with_intrinsics(
        "k-ds-small",
        |sc| intrinsics_with(sc, "0.0001", "1e-9"),
        &["within 10 mm of the camera", "depth_scale"],
    );
}

#[test]
fn intrinsics_principal_point_far_outside_the_image_is_refused() {
    with_intrinsics(
        "k-ppx",
        |sc| intrinsics_with(sc, "436.584", "1e30"),
        &["ppx 1e30 px lies far outside the 848 px wide image"],
    );
}

#[test]
fn intrinsics_size_not_matching_the_png_names_both() {
    let s = Scratch::new("k-size");
    let scene = s.scene("open_none_0000");
    let k = scene.join("intrinsics.json");
    std::fs::write(
        &k,
        intrinsics_with(&scene, "\"width\": 848", "\"width\": 640"),
    )
    .unwrap();
    let d = scene.join("depth.png");
    fit_fails(
        &[&scene],
        &[],
        "input",
        &[
            &k.display().to_string(),
            &format!(
                "intrinsics are for 640x480 px but {} is 848x480 px",
                d.display()
            ),
        ],
    );
}

#[test]
fn intrinsics_width_negative_zero_or_too_large_is_refused() {
    with_intrinsics(
        "k-w-neg",
        |sc| intrinsics_with(sc, "\"width\": 848", "\"width\": -848"),
        &["JSON: invalid value"],
    );
    with_intrinsics(
        "k-w0",
        |sc| intrinsics_with(sc, "\"width\": 848", "\"width\": 0"),
        &["image width and height must be > 0 px"],
    );
    with_intrinsics(
        "k-w-big",
        |sc| intrinsics_with(sc, "\"width\": 848", "\"width\": 70000"),
        &["width 70000 px does not fit"],
    );
}

// ---------------------------------------------------------------------------------------------
// Files and directories
// ---------------------------------------------------------------------------------------------

#[test]
fn a_missing_file_is_reported_and_fails_the_run() {
    let s = Scratch::new("missing");
    let p = s.path("absent.ply");
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "no such file or directory"],
    );
}

#[test]
fn a_missing_frame_file_is_an_open_error_said_once() {
    let s = Scratch::new("missing-frame");
    let scene = s.scene("open_none_0000");
    let [d, m, _] = frame(&scene);
    let k = s.path("absent.json");
    let msg = fit_frame_fails(
        [&d, &m, &k],
        "input",
        &[
            &k.display().to_string(),
            "cannot open: No such file or directory",
        ],
    );
    assert_eq!(msg.matches("No such file").count(), 1, "{msg}");
}

#[test]
fn a_directory_without_inputs_is_reported() {
    let s = Scratch::new("empty-dir");
    let d = s.path("nothing");
    std::fs::create_dir_all(&d).unwrap();
    s.file(
        "nothing/depth.png",
        &std::fs::read(sample("open_none_0000").join("depth.png")).unwrap(),
    );
    fit_fails(
        &[&d],
        &[],
        "input",
        &[
            &d.display().to_string(),
            "directory holds neither cloud.ply nor depth.png + mask.png + intrinsics.json",
        ],
    );
}

#[test]
fn an_unknown_file_kind_is_reported() {
    let s = Scratch::new("unknown-kind");
    let p = s.file("cloud.xyz", b"1 2 3\n");
    fit_fails(
        &[&p],
        &[],
        "input",
        &[&p.display().to_string(), "unknown input kind"],
    );
}

#[test]
fn one_bad_input_among_good_ones_fails_the_run_but_not_the_others() {
    let s = Scratch::new("mixed");
    let bad = s.file("bad.ply", b"ply\nformat ascii 1.0\n");
    let good = sample("open_none_0000");
    let run = mouthpose(&[
        OsString::from("fit"),
        "--json".into(),
        good.clone().into(),
        bad.clone().into(),
    ]);
    run.expect_status(SOME_FAILED)
        .says(&["1 of 2 inputs failed"]);
    let lines = run.json_lines();
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["ok"], true, "{}", lines[0]);
    assert_eq!(lines[1]["ok"], false);
    assert!(lines[1]["error"]["message"]
        .as_str()
        .unwrap()
        .contains(&bad.display().to_string()));
}

#[test]
fn no_input_at_all_is_a_fatal_error() {
    mouthpose(&["fit"]).expect_status(FATAL).says(&["no input"]);
}

#[test]
fn voxel_command_on_a_cloud_without_finite_points_fails() {
    let s = Scratch::new("voxel-nan");
    let p = s.file(
        "nan.ply",
        (ply_header(3, "ascii") + &"nan 0 0\n".repeat(3)).as_bytes(),
    );
    let out = s.path("out.ply");
    mouthpose(&[
        OsString::from("voxel"),
        p.clone().into(),
        "--voxel".into(),
        "1".into(),
        "--out".into(),
        out.clone().into(),
    ])
    .expect_status(FATAL)
    .says(&[
        &p.display().to_string(),
        "all 3 points have NaN or infinite coordinates",
    ]);
    assert!(!out.exists(), "nothing written");
}

// ---------------------------------------------------------------------------------------------
// Arguments
// ---------------------------------------------------------------------------------------------

#[test]
fn voxel_zero_means_no_down_sampling() {
    let lines = fit_ok(&[&sample("open_none_0000")], &["--voxel", "0"]);
    let pts = &lines[0]["points"];
    assert_eq!(
        pts["voxels"], pts["valid"],
        "every valid point is its own cell: {pts}"
    );
    let lines = fit_ok(
        &[&sample("open_none_0000")],
        &["--voxel", "0", "--mode", "paper", "--state", "open"],
    );
    assert_eq!(lines[0]["points"]["voxels"], lines[0]["points"]["valid"]);
}

#[test]
fn voxel_sizes_negative_nan_infinite_or_huge_are_usage_errors() {
    let scene = sample("open_none_0000");
    for bad in ["-1", "-0.001", "NaN", "inf", "1e9", "0.01", "51", "abc"] {
        for cmd in ["fit", "eval"] {
            let run = mouthpose(&[
                OsString::from(cmd),
                scene.clone().into(),
                format!("--voxel={bad}").into(),
            ]);
            run.expect_status(USAGE).says(&["--voxel", bad]);
            assert!(run.stdout.is_empty(), "nothing estimated: {}", run.stdout);
        }
    }
    mouthpose(&["fit", "--voxel", "-2", "x.ply"])
        .expect_status(USAGE)
        .says(&["voxel size must be 0 (off) or within 0.05..=50 mm"]);
}

#[test]
fn capacity_zero_or_beyond_memory_is_a_usage_error() {
    let scene = sample("open_none_0000");
    for bad in ["0", "-5", "99999999999999", "16777217", "lots"] {
        mouthpose(&[
            OsString::from("fit"),
            scene.clone().into(),
            format!("--capacity={bad}").into(),
        ])
        .expect_status(USAGE)
        .says(&["--capacity", "must be 1..=16777216 cells"]);
    }
}

#[test]
fn a_cloud_larger_than_the_capacity_is_a_typed_capacity_error() {
    let scene = sample("open_none_0000");
    // 3894 valid points, one cell each without down-sampling.
    let msg = fit_fails(
        &[&scene],
        &["--capacity", "2000", "--voxel", "0"],
        "capacity_exceeded",
        &["grid holds 2000 cells"],
    );
    assert!(msg.contains("points dropped"), "{msg}");
    // The smallest grid there is: the same typed error.
    fit_fails(
        &[&scene],
        &["--capacity", "1"],
        "capacity_exceeded",
        &["grid holds 1 cells"],
    );
    // ... and the firmware's 4096 cells are enough at 1 mm.
    fit_ok(&[&scene], &["--capacity", "4096"]);
}

#[test]
fn unknown_option_values_are_usage_errors() {
    for args in [
        ["--mode", "magic"],
        ["--state", "ajar"],
        ["--anchor", "moon"],
        ["--prefer", "both"],
    ] {
        mouthpose(&["fit", args[0], args[1], "x.ply"])
            .expect_status(USAGE)
            .says(&[args[1], "invalid value"]);
    }
}

#[test]
fn stream_without_a_port_is_a_usage_error() {
    mouthpose(&["stream", sample("open_none_0000").to_str().unwrap()])
        .expect_status(USAGE)
        .says(&["--port"]);
}

#[test]
fn stream_to_a_missing_port_is_a_fatal_error_naming_it() {
    let s = Scratch::new("stream-port");
    let port = s.path("no-such-tty");
    mouthpose(&[
        OsString::from("stream"),
        "--port".into(),
        port.clone().into(),
        sample("open_none_0000").into(),
    ])
    .expect_status(FATAL)
    .says(&[&port.display().to_string()]);
}

#[test]
fn stream_with_a_bad_voxel_size_is_refused_before_opening_the_port() {
    mouthpose(&["stream", "--port", "/dev/null", "--voxel", "-3", "x.ply"])
        .expect_status(USAGE)
        .says(&["--voxel", "-3"]);
}

#[test]
fn eval_on_an_empty_or_missing_directory_is_a_fatal_error() {
    let s = Scratch::new("eval-empty");
    let d = s.path("none");
    std::fs::create_dir_all(&d).unwrap();
    mouthpose(&[OsString::from("eval"), d.clone().into()])
        .expect_status(FATAL)
        .says(&[
            &d.display().to_string(),
            "no scene directories with truth.json",
        ]);
    let gone = s.path("gone");
    mouthpose(&[OsString::from("eval"), gone.clone().into()])
        .expect_status(FATAL)
        .says(&[&gone.display().to_string()]);
}

#[test]
fn eval_with_a_corrupt_truth_file_names_it() {
    let s = Scratch::new("eval-truth");
    s.scene("open_none_0000");
    let t = s.file(
        "open_none_0000/truth.json",
        b"{\"format\": \"mouthpose-truth/1\", \"state\":",
    );
    mouthpose(&[OsString::from("eval"), s.0.clone().into()])
        .expect_status(FATAL)
        .says(&[&t.display().to_string(), "not a mouthpose-truth/1 file"]);
}

#[test]
fn fit_with_a_corrupt_truth_file_still_fits_and_warns_naming_it() {
    let s = Scratch::new("fit-truth");
    let scene = s.scene("open_none_0000");
    let t = s.file(
        "open_none_0000/truth.json",
        b"{\"format\": \"mouthpose-truth/1\", \"state\":",
    );
    let run = mouthpose(&[OsString::from("fit"), scene.into_os_string()]);
    run.expect_status(0)
        .says(&["warning", &t.display().to_string()]);
    assert!(
        !run.stdout.contains("\n  truth "),
        "no truth line without a readable truth:\n{}",
        run.stdout
    );
}
