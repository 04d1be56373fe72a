//! The D405 sensor model: what turns the true depth of [`Frame`] into depth counts.
//!
//! Per pixel (camera z in mm), in one pass:
//! 1. **Stereo occlusion** ("shadow"): the D405 (passive stereo, baseline [`BASELINE_MM`] =
//!    18 mm, depth in the left imager's frame, right imager at +x) has no depth where the right
//!    imager cannot see the point: pixel u is dropped when some pixel u' > u on the same row
//!    has `u' - f B / z(u') < u - f B / z(u) - 0.3`. This leaves a band without data left of
//!    every near object (the face against the wall, the spoon against the lips, the lip
//!    edge against the cavity). Pixels with `u < f B / z` (not seen by the right imager at
//!    all) and depths below [`MIN_RANGE_MM`] are dropped too.
//! 2. **Flying pixels**: a pixel whose true depth differs from a 4-neighbour's by more than
//!    `max(3 mm, 1.5 % z)` is a depth-edge pixel; with probability 2-6 % (per scene) its depth
//!    becomes `z + w (z_nb - z)`, `w` uniform in 0.15-0.85, `z_nb` the most different
//!    neighbour: points strung between foreground and background.
//! 3. **Noise**: `sigma = sigma0 (z / 200 mm)^2 k_incidence k_surface`, `sigma0` uniform in
//!    0.10-0.20 mm per scene (so 0.10-0.20 mm at 200 mm, 0.31-0.61 mm at 350 mm, 2.5-5 mm
//!    at 1 m), `k_incidence = sqrt(1 + |grad z|^2)` (depth slope per lateral mm, at most 3),
//!    `k_surface` 1.0 skin/background, 1.1 lip, 1.3 wall/teeth/tongue, 1.5 cavity, 1.2 food,
//!    1.8 spoon metal. The noise is `sigma (0.8 n_white + 0.6 n_patch)`, `n_patch` a bilinear
//!    N(0, 1) field on a 6 px grid (stereo matching correlates neighbours).
//! 4. **Dropouts** (0 = no data): 0.8 % skin, 1 % lip, 4 % inner wall, 2 % teeth, tongue
//!    4 % + 40 % x smoothstep(12, 30 mm behind the lip edge), cavity 5 % + 90 % x
//!    smoothstep(8, 22 mm behind the lip edge) (at most 97 %: the dark throat), 2 % food,
//!    6 % spoon, 6 % background.
//! 5. **Quantisation**: `round(z / 0.1 mm)` counts; 0 where nothing was measured.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::face::{smoothstep, uni};
use super::render::{Camera, Frame};
use super::{Surface, DEPTH_UNIT_MM};

/// D405 stereo baseline, mm.
pub const BASELINE_MM: f64 = 18.0;
/// D405 minimum depth, mm (closer points give no data).
pub const MIN_RANGE_MM: f64 = 70.0;
/// Spacing of the correlated noise grid, pixels.
const PATCH_PX: usize = 6;

/// What the sensor model drew and did.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorInfo {
    /// Noise sigma at 200 mm, mm.
    pub sigma0_mm: f64,
    /// Probability of an edge pixel flying.
    pub flying_probability: f64,
    /// Flying pixels made.
    pub flying_px: usize,
    /// Pixels lost to stereo occlusion, the left band or the minimum range.
    pub shadow_px: usize,
    /// Pixels dropped at random.
    pub dropout_px: usize,
}

fn surface_factor(s: Surface) -> f64 {
    match s {
        Surface::Lip => 1.1,
        Surface::InnerWall | Surface::Teeth | Surface::Tongue => 1.3,
        Surface::Cavity => 1.5,
        Surface::Food => 1.2,
        Surface::SpoonBowl | Surface::SpoonHandle => 1.8,
        _ => 1.0,
    }
}

fn dropout_probability(s: Surface, behind_mm: f64) -> f64 {
    match s {
        Surface::Nothing => 1.0,
        Surface::Skin => 0.008,
        Surface::Lip => 0.01,
        Surface::InnerWall => 0.04,
        Surface::Teeth | Surface::Food => 0.02,
        Surface::Tongue => 0.04 + 0.4 * smoothstep(12.0, 30.0, behind_mm),
        Surface::Cavity => (0.05 + 0.9 * smoothstep(8.0, 22.0, behind_mm)).min(0.97),
        Surface::SpoonBowl | Surface::SpoonHandle | Surface::Background => 0.06,
    }
}

/// Rows per sensor chunk; chunk `k` draws from its own generator (scene seed, stream
/// `CHUNK_STREAM0 + k`), so the frame does not depend on how chunks are spread over threads.
const CHUNK_ROWS: usize = 16;
/// Stream of the first chunk's generator.
const CHUNK_STREAM0: u64 = 1000;

/// Scene-level sensor draws shared by all chunks.
struct Shared<'a> {
    frame: &'a Frame,
    fb: f64,
    fx: f64,
    sigma0_mm: f64,
    flying_probability: f64,
    patch: Vec<f64>,
    patch_w: usize,
    seed: u64,
}

/// Per-chunk counts.
#[derive(Default)]
struct ChunkStats {
    flying_px: usize,
    shadow_px: usize,
    dropout_px: usize,
}

/// Turns the true depth of `frame` into D405 depth counts (see the module docs). Scene-level
/// draws (noise level, flying probability, patchy noise field) come from `rng`; per-pixel
/// draws from per-chunk generators derived from `seed`. `threads` does not change the result.
pub fn simulate(
    frame: &Frame,
    camera: &Camera,
    rng: &mut ChaCha8Rng,
    seed: u64,
    threads: usize,
) -> (Vec<u16>, SensorInfo) {
    let (w, h) = (frame.width, frame.height);
    let sigma0_mm = uni(rng, 0.10, 0.20);
    let flying_probability = uni(rng, 0.02, 0.06);
    let (gw, gh) = (w / PATCH_PX + 2, h / PATCH_PX + 2);
    let patch: Vec<f64> = (0..gw * gh).map(|_| rng.sample(StandardNormal)).collect();
    let shared = Shared {
        frame,
        fb: camera.fx * BASELINE_MM,
        fx: camera.fx,
        sigma0_mm,
        flying_probability,
        patch,
        patch_w: gw,
        seed,
    };

    let mut counts = vec![0u16; w * h];
    let jobs: Vec<(usize, &mut [u16])> = counts.chunks_mut(CHUNK_ROWS * w).enumerate().collect();
    let stats: Vec<ChunkStats> = if threads <= 1 {
        jobs.into_iter()
            .map(|(k, out)| shared.chunk(k, out))
            .collect()
    } else {
        let queue = std::sync::Mutex::new(jobs);
        let results = std::sync::Mutex::new(Vec::new());
        std::thread::scope(|scope| {
            for _ in 0..threads.min(16) {
                scope.spawn(|| loop {
                    let job = queue
                        .lock()
                        .expect("no panics while holding the lock")
                        .pop();
                    let Some((k, out)) = job else { break };
                    let st = shared.chunk(k, out);
                    results
                        .lock()
                        .expect("no panics while holding the lock")
                        .push(st);
                });
            }
        });
        results.into_inner().expect("threads joined")
    };
    let sum = |f: fn(&ChunkStats) -> usize| stats.iter().map(f).sum::<usize>();
    let info = SensorInfo {
        sigma0_mm,
        flying_probability,
        flying_px: sum(|s| s.flying_px),
        shadow_px: sum(|s| s.shadow_px),
        dropout_px: sum(|s| s.dropout_px),
    };
    (counts, info)
}

impl Shared<'_> {
    /// Simulates rows `k * CHUNK_ROWS ..` into `out`.
    fn chunk(&self, k: usize, out: &mut [u16]) -> ChunkStats {
        let frame = self.frame;
        let (w, h) = (frame.width, frame.height);
        let truth = &frame.z_mm;
        let mut rng = super::scene_rng(self.seed, CHUNK_STREAM0 + k as u64);
        let mut st = ChunkStats::default();
        let mut lost = vec![false; w];
        let inv_patch = 1.0 / PATCH_PX as f64;
        let gw = self.patch_w;
        for (r, out_row) in out.chunks_mut(w).enumerate() {
            let v = k * CHUNK_ROWS + r;
            let row = v * w;
            // 1. Stereo occlusion along the row, right to left.
            let mut min_right = f64::INFINITY;
            for u in (0..w).rev() {
                let z = f64::from(truth[row + u]);
                lost[u] = true;
                if z <= 0.0 {
                    continue;
                }
                let x_right = u as f64 - self.fb / z;
                lost[u] = z < MIN_RANGE_MM || x_right < 0.0 || min_right < x_right - 0.3;
                st.shadow_px += usize::from(lost[u]);
                min_right = min_right.min(x_right);
            }
            let gy = v as f64 * inv_patch;
            let iy = gy as usize;
            let fy = gy - iy as f64;
            let (p0, p1) = (
                &self.patch[iy * gw..(iy + 1) * gw],
                &self.patch[(iy + 1) * gw..(iy + 2) * gw],
            );
            for (u, count) in out_row.iter_mut().enumerate() {
                *count = 0;
                if lost[u] {
                    continue;
                }
                let i = row + u;
                let surface = frame.surface[i];
                // 4. Dropouts.
                let p_drop = dropout_probability(surface, f64::from(frame.behind_edge_mm[i]));
                if rng.random::<f64>() < p_drop {
                    st.dropout_px += 1;
                    continue;
                }
                let zt = f64::from(truth[i]);
                let at = |j: usize| f64::from(truth[j]);
                let inner = u > 0 && u + 1 < w && v > 0 && v + 1 < h;
                // 2. Flying pixels (not on the image border).
                let mut z = zt;
                if inner {
                    let (mut diff, mut z_nb) = (0.0f64, zt);
                    for j in [i - 1, i + 1, i - w, i + w] {
                        let zn = at(j);
                        if zn > 0.0 && (zn - zt).abs() > diff {
                            diff = (zn - zt).abs();
                            z_nb = zn;
                        }
                    }
                    if diff > (0.015 * zt).max(3.0) && rng.random_bool(self.flying_probability) {
                        z = zt + uni(&mut rng, 0.15, 0.85) * (z_nb - zt);
                        st.flying_px += 1;
                    }
                }
                // 3. Noise: slope per lateral millimetre from neighbours on the same surface.
                let (mut sx, mut sy) = (0.0, 0.0);
                if inner {
                    let near = 0.03 * zt + 2.0;
                    let per_mm = self.fx / (2.0 * zt);
                    let slope = |a: f64, b: f64| {
                        if a > 0.0 && b > 0.0 && (a - b).abs() < near {
                            (a - b) * per_mm
                        } else {
                            0.0
                        }
                    };
                    sx = slope(at(i + 1), at(i - 1));
                    sy = slope(at(i + w), at(i - w));
                }
                let k_inc = (1.0 + sx * sx + sy * sy).sqrt().min(3.0);
                let q = zt * (1.0 / 200.0);
                let sigma = self.sigma0_mm * q * q * k_inc * surface_factor(surface);
                let gx = u as f64 * inv_patch;
                let ix = gx as usize;
                let fx = gx - ix as f64;
                let n_patch = (1.0 - fy) * (p0[ix] + fx * (p0[ix + 1] - p0[ix]))
                    + fy * (p1[ix] + fx * (p1[ix + 1] - p1[ix]));
                let n_white: f64 = rng.sample(StandardNormal);
                // 5. Quantisation.
                let c = (z + sigma * (0.8 * n_white + 0.6 * n_patch)) * (1.0 / DEPTH_UNIT_MM) + 0.5;
                *count = if c >= 1.0 && c < f64::from(u16::MAX) {
                    c as u16
                } else {
                    0
                };
            }
        }
        st
    }
}
