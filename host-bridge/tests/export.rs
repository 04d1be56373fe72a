//! `fit --export-ply`: the written PLY holds, colour by colour, what it documents: the input
//! cloud (red), the skin ring (cyan; depth frames in the robust mode only), the traced contour
//! (magenta), the fitted model (blue) and the 20 mm posture arrow (green) along the printed
//! normal. Scenes are the committed samples (`samples/`).

use std::path::{Path, PathBuf};
use std::process::Command;

const RED: [u8; 3] = [220, 40, 40];
const CYAN: [u8; 3] = [40, 200, 220];
const MAGENTA: [u8; 3] = [200, 40, 200];
const BLUE: [u8; 3] = [40, 80, 230];
const GREEN: [u8; 3] = [30, 190, 60];

/// A point of the PLY (mm) and its colour.
type Coloured = ([f32; 3], [u8; 3]);

fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../samples")
        .join(name)
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("export-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create scratch directory");
    d
}

/// Runs `mouthpose fit --json --export-ply OUT ARGS...`: the JSON line and the PLY's points
/// with their colours.
fn export(out: &Path, args: &[&str]) -> (serde_json::Value, Vec<Coloured>) {
    let run = Command::new(env!("CARGO_BIN_EXE_mouthpose"))
        .args(["fit", "--json", "--export-ply"])
        .arg(out)
        .args(args)
        .output()
        .expect("run mouthpose");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let json = serde_json::from_slice(&run.stdout).expect("one JSON object");
    (json, read_coloured_ply(out))
}

/// A binary little-endian PLY of `x y z` floats and `red green blue` bytes, as the export
/// writes it (the header is checked line by line).
fn read_coloured_ply(path: &Path) -> Vec<Coloured> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let end = b"end_header\n";
    let at = bytes
        .windows(end.len())
        .position(|w| w == end)
        .expect("a PLY header");
    let header = std::str::from_utf8(&bytes[..at]).expect("an ASCII header");
    let mut lines = header.lines().filter(|l| !l.starts_with("comment"));
    assert_eq!(lines.next(), Some("ply"));
    assert_eq!(lines.next(), Some("format binary_little_endian 1.0"));
    let n: usize = lines
        .next()
        .and_then(|l| l.strip_prefix("element vertex "))
        .and_then(|c| c.parse().ok())
        .expect("a vertex count");
    let props: Vec<&str> = lines.collect();
    assert_eq!(
        props,
        [
            "property float x",
            "property float y",
            "property float z",
            "property uchar red",
            "property uchar green",
            "property uchar blue"
        ]
    );
    let body = &bytes[at + end.len()..];
    assert_eq!(body.len(), n * 15, "{n} vertices of 15 bytes");
    body.chunks_exact(15)
        .map(|r| {
            let f = |i: usize| f32::from_le_bytes(r[4 * i..4 * i + 4].try_into().unwrap());
            ([f(0), f(1), f(2)], [r[12], r[13], r[14]])
        })
        .collect()
}

fn of(points: &[Coloured], colour: [u8; 3]) -> Vec<[f32; 3]> {
    points
        .iter()
        .filter(|(_, c)| *c == colour)
        .map(|(p, _)| *p)
        .collect()
}

fn vec3(v: &serde_json::Value) -> [f32; 3] {
    let a = v.as_array().expect("an array of 3");
    [0, 1, 2].map(|i| a[i].as_f64().expect("a number") as f32)
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// A depth frame in the robust mode: every part is there, the ring round the mouth, outside
/// the cloud, and the arrow along the printed normal.
#[test]
fn a_depth_frame_exports_cloud_ring_contour_model_and_arrow() {
    let dir = scratch("depth");
    let out = dir.join("open.ply");
    let scene = sample("open_none_0000");
    let (json, points) = export(&out, &[scene.to_str().unwrap()]);
    assert_eq!(json["ok"], true, "{json}");
    let centre = vec3(&json["centre_mm"]);
    let normal = vec3(&json["normal"]);
    let cloud = of(&points, RED);
    let ring = of(&points, CYAN);
    let contour = of(&points, MAGENTA);
    let model = of(&points, BLUE);
    let arrow = of(&points, GREEN);
    assert_eq!(
        cloud.len() + ring.len() + contour.len() + model.len() + arrow.len(),
        points.len(),
        "only the documented colours"
    );
    assert_eq!(
        cloud.len() as u64,
        json["points"]["valid"].as_u64().unwrap(),
        "the cloud is the valid masked pixels"
    );
    assert!(ring.len() > 200, "{} ring points", ring.len());
    // The ring lies round the mouth: within 45 mm of its centre, and not on the cloud.
    for p in &ring {
        assert!(
            dist(*p, centre) < 45.0,
            "ring point {p:?} far from {centre:?}"
        );
    }
    let on_cloud = ring
        .iter()
        .filter(|r| cloud.iter().any(|c| dist(**r, *c) < 1e-3))
        .count();
    assert_eq!(on_cloud, 0, "ring points on masked pixels");
    assert!(!contour.is_empty());
    assert_eq!(model.len(), 360, "a circle drawn at every degree");
    assert_eq!(arrow.len(), 201);
    for p in &arrow {
        let d = [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]];
        let t = d[0] * normal[0] + d[1] * normal[1] + d[2] * normal[2];
        let off = dist(
            *p,
            [
                centre[0] + t * normal[0],
                centre[1] + t * normal[1],
                centre[2] + t * normal[2],
            ],
        );
        assert!((-1e-3..=20.001).contains(&t) && off < 1e-3, "{p:?}");
    }
}

/// No ring without one: `--no-skin`, the paper mode and a cloud input export none.
#[test]
fn no_ring_is_exported_where_none_is_used() {
    let dir = scratch("none");
    let scene = sample("closed_none_0000");
    let s = scene.to_str().unwrap();
    let cloud_ply = scene.join("cloud.ply");
    for (name, args) in [
        ("no-skin", vec![s, "--no-skin"]),
        ("paper", vec![s, "--mode", "paper"]),
        ("cloud", vec![cloud_ply.to_str().unwrap()]),
    ] {
        let (json, points) = export(&dir.join(format!("{name}.ply")), &args);
        assert_eq!(json["ok"], true, "{name}: {json}");
        assert!(of(&points, RED).len() > 500, "{name}: the cloud");
        assert!(of(&points, CYAN).is_empty(), "{name}: a ring was exported");
    }
}
