//! Benchmark scenes shared by the bench targets: synthetic D405-like frames (the synth
//! library's face, renderer, segmenter and sensor) whose masks hold about 1k, 3k, 10k and 50k
//! valid pixels.
//!
//! The point count of a clean mouth scene is set by the mouth's size in pixels: it grows with
//! the focal length squared and falls with the distance squared. A scene of a target size is
//! made by drawing one scene from the synth's distributions (camera, face, head pose) and then
//! re-rendering it with the mouth centre moved along its line of sight until the mask holds the
//! target number of points within [`TOLERANCE`]. 848 x 480 (the D405) reaches 10k points with
//! the mouth at 95-118 mm (closed mouths have the smallest masks); 50k would need it closer
//! than the D405's 70 mm minimum, so the largest size uses a camera of twice the resolution
//! (1696 x 960, focal lengths doubled; mouth at 84-107 mm).
//!
//! Everything is deterministic: same constants, same scenes, bit for bit (the synth's
//! determinism guarantee).

#![allow(dead_code)] // Each bench target uses a part of this module.

use std::path::Path;

use anyhow::Context;
use mouthpose::input::{Input, SCENE_DEPTH, SCENE_INTRINSICS, SCENE_MASK};
use mouthpose::io::{self, DepthImage, MaskImage};
use mouthpose::synth::{face, render, scene_seed, segment, sensor, MouthState, Perturb};
use mouthpose_kernel::camera::{self, Intrinsics};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Target point counts (valid masked pixels per frame).
pub const SIZES: [usize; 4] = [1_000, 3_000, 10_000, 50_000];
/// Voxel edges benchmarked, mm (0 = no down-sampling).
pub const VOXELS_MM: [f32; 4] = [0.0, 1.0, 2.0, 3.0];
/// Master seed of the benchmark scenes (issue #5).
pub const SEED: u64 = 5;
/// Largest head rotation, degrees (the synth's default).
pub const MAX_TILT_DEG: f64 = 35.0;
/// Relative tolerance on the point count of a scene.
pub const TOLERANCE: f64 = 0.03;
/// Nearest and farthest mouth-centre depth the calibration may use, mm (synth's limits).
const RANGE_LIMITS_MM: [f64; 2] = [80.0, 1000.0];
/// File with the scene's description, next to depth.png, mask.png and intrinsics.json.
pub const SCENE_META: &str = "bench.json";

/// One benchmark scene.
#[derive(Debug, Clone)]
pub struct BenchScene {
    /// Directory name: `<size>_<state>`, e.g. `10000_half_open`.
    pub name: String,
    /// Target point count.
    pub target_points: usize,
    /// Mouth state (given to both pipelines, as a segmenter gives it).
    pub state: MouthState,
    /// Image scale relative to the D405's 848 x 480.
    pub scale: usize,
    /// Mouth-centre depth the calibration chose, mm.
    pub z_mm: f64,
    /// Masked pixels.
    pub masked_px: usize,
    /// Masked pixels with a depth measurement: the points the pipeline gets.
    pub points: usize,
    /// The depth frame.
    pub input: Input,
}

impl BenchScene {
    /// The frame's intrinsics.
    pub fn intrinsics(&self) -> Intrinsics {
        match &self.input {
            Input::Depth { intrinsics, .. } => *intrinsics,
            Input::Cloud(_) => unreachable!("benchmark scenes are depth frames"),
        }
    }

    /// The frame's depth counts and mask.
    pub fn frame(&self) -> (&DepthImage, &MaskImage) {
        match &self.input {
            Input::Depth { depth, mask, .. } => (depth, mask),
            Input::Cloud(_) => unreachable!("benchmark scenes are depth frames"),
        }
    }

    /// The deprojected valid points (Eq. 1), mm, in row-major pixel order.
    pub fn cloud_mm(&self) -> Vec<[f32; 3]> {
        let k = self.intrinsics();
        let (depth, mask) = self.frame();
        let w = depth.width as usize;
        let mut out = Vec::with_capacity(self.points);
        for v in 0..depth.height as usize {
            let r = v * w..(v + 1) * w;
            camera::deproject_row(&k, v as u16, &depth.data[r.clone()], &mask.data[r], |p| {
                out.push(p)
            })
            .expect("rows have the image width");
        }
        out
    }

    /// Writes `depth.png`, `mask.png`, `intrinsics.json` (what `mouthpose fit DIR` reads) and
    /// `bench.json` (state, sizes) into `dir`.
    pub fn write(&self, dir: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create directory", dir.display()))?;
        let (depth, mask) = self.frame();
        io::write_depth_png(&dir.join(SCENE_DEPTH), depth)?;
        io::write_mask_png(&dir.join(SCENE_MASK), mask)?;
        io::write_intrinsics(&dir.join(SCENE_INTRINSICS), &self.intrinsics())?;
        let meta = serde_json::json!({
            "name": self.name,
            "state": self.state.name(),
            "target_points": self.target_points,
            "points": self.points,
            "masked_px": self.masked_px,
            "scale": self.scale,
            "width_px": depth.width,
            "height_px": depth.height,
            "z_mm": self.z_mm,
            "seed": SEED,
        });
        let path = dir.join(SCENE_META);
        std::fs::write(&path, format!("{meta:#}\n"))
            .with_context(|| format!("{}: cannot write", path.display()))
    }
}

/// A ChaCha8 generator for one part of a scene, as the synth seeds them (stream 0: scene,
/// 1: mask, 2: sensor).
fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// Renders the scene of `seed` with the mouth centre at depth `z_mm` on a camera `scale`
/// times the D405's resolution. Returns the frame and its (masked, valid) pixel counts.
fn render_at(state: MouthState, seed: u64, scale: usize, z_mm: f64) -> (Input, usize, usize) {
    let mut r = rng(seed, 0);
    let mut cam = render::Camera::sample(&mut r);
    let s = scale as f64;
    // Pixel centres at integer coordinates: a pixel of the base camera covers s x s pixels.
    cam = render::Camera {
        width: cam.width * scale,
        height: cam.height * scale,
        fx: cam.fx * s,
        fy: cam.fy * s,
        ppx: (cam.ppx + 0.5) * s - 0.5,
        ppy: (cam.ppy + 0.5) * s - 0.5,
    };
    let face = face::FaceModel::sample(state, &mut r);
    let pose = render::Pose::sample(&mut r, &cam, MAX_TILT_DEG, [z_mm, z_mm]);
    let background = render::Background::sample(&mut r, &pose);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let frame = render::render(&cam, &pose, &face, None, &background, threads);
    let mask = segment::nominal_mask(&cam, &pose, &face, &frame, &mut rng(seed, 1));
    let (counts, _) = sensor::simulate(&frame, &cam, &mut rng(seed, 2), seed, threads);
    let masked = mask.iter().filter(|&&m| m != 0).count();
    let valid = mask
        .iter()
        .zip(&counts)
        .filter(|(&m, &d)| m != 0 && d != 0)
        .count();
    let intrinsics = cam.intrinsics();
    let (w, h) = (u32::from(intrinsics.width), u32::from(intrinsics.height));
    let input = Input::Depth {
        depth: DepthImage {
            width: w,
            height: h,
            data: counts,
        },
        mask: MaskImage {
            width: w,
            height: h,
            data: mask,
        },
        intrinsics,
    };
    (input, masked, valid)
}

/// The image scale used for a target size: 1 (848 x 480) up to 10k points, 2 above.
pub fn scale_for(target_points: usize) -> usize {
    if target_points > 20_000 {
        2
    } else {
        1
    }
}

/// Makes the scene of `state` with about `target_points` valid points.
///
/// # Errors
/// If the calibration does not reach the target within [`TOLERANCE`] (the scene cannot get
/// that large or small within the synth's depth range).
pub fn make(state: MouthState, target_points: usize) -> anyhow::Result<BenchScene> {
    let index = SIZES.iter().position(|&s| s == target_points).unwrap_or(0) as u64;
    let seed = scene_seed(SEED, state, Perturb::None, index);
    let scale = scale_for(target_points);
    let target = target_points as f64;
    let mut z = 250.0 * scale as f64;
    let mut best: Option<(f64, f64, Input, usize, usize)> = None;
    for _ in 0..8 {
        let (input, masked, valid) = render_at(state, seed, scale, z);
        let err = (valid as f64 / target - 1.0).abs();
        let better = best.as_ref().is_none_or(|b| err < b.0);
        let next = (z * (valid.max(1) as f64 / target).sqrt())
            .clamp(RANGE_LIMITS_MM[0], RANGE_LIMITS_MM[1]);
        if better {
            best = Some((err, z, input, masked, valid));
        }
        if err <= TOLERANCE || next == z {
            break;
        }
        // Mask areas scale with 1 / z^2.
        z = next;
    }
    let (err, z_mm, input, masked_px, points) = best.expect("at least one render");
    if err > TOLERANCE {
        anyhow::bail!(
            "{} scene: {points} points at {z_mm:.1} mm, target {target_points} +- {:.0} %",
            state.name(),
            TOLERANCE * 100.0
        );
    }
    Ok(BenchScene {
        name: format!("{target_points}_{}", state.name()),
        target_points,
        state,
        scale,
        z_mm,
        masked_px,
        points,
        input,
    })
}

/// The scenes of every state at every size in `sizes` (sizes outer, states inner).
///
/// # Panics
/// If a scene cannot be calibrated (a bench cannot run without its inputs).
pub fn scenes(sizes: &[usize]) -> Vec<BenchScene> {
    sizes
        .iter()
        .flat_map(|&n| MouthState::ALL.iter().map(move |&s| (s, n)))
        .map(|(s, n)| make(s, n).unwrap_or_else(|e| panic!("benchmark scene: {e:#}")))
        .collect()
}

/// True when the bench binary runs under `cargo bench` (which passes `--bench`); false under
/// `cargo test` (or with `--test`), where each benchmark should run once, quickly.
pub fn bench_mode() -> bool {
    let has = |flag: &str| std::env::args().any(|a| a == flag);
    has("--bench") && !has("--test")
}

/// The kernel's mouth state for a synth state.
pub fn kernel_state(s: MouthState) -> mouthpose_kernel::MouthState {
    s.into()
}
