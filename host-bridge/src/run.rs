//! Runs the kernel in-process on one input: the same streaming pipeline the device runs.

use std::time::Instant;

use mouthpose_kernel::pipeline::{Config, Estimator};
use mouthpose_kernel::voxel::{Anchor, Voxel};
use mouthpose_kernel::{Error, Estimate, Mode};

use crate::commands::options::MAX_CAPACITY_CELLS;
use crate::input::Input;
use crate::skin_ring::{ring_runs, RingSpec};

/// Kernel time for one input, microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Timing {
    /// Deprojection + voxel accumulation.
    pub voxel_us: f64,
    /// Everything after the grid is filled (gating, fits, pose).
    pub fit_us: f64,
    /// `voxel_us + fit_us`.
    pub total: f64,
}

/// Voxel storage for an input: room for every point twice over, so that the open-addressing
/// table stays sparse, or exactly `capacity` cells when the caller wants a device's limit.
/// Never more than [`MAX_CAPACITY_CELLS`] (320 MiB): a larger cloud that needs more cells than
/// that is the kernel's typed `capacity_exceeded`, not a failed allocation.
pub fn storage_for(input: &Input, capacity: Option<usize>) -> Vec<Voxel> {
    let n = capacity.unwrap_or_else(|| input.max_points().saturating_mul(2).max(1024));
    vec![Voxel::EMPTY; n.clamp(1, MAX_CAPACITY_CELLS)]
}

/// The per-axis minimum of the finite points (Open3D's `GetMinBound`), mm.
pub fn min_bound(points: &[[f32; 3]]) -> [f32; 3] {
    let mut m = [f32::INFINITY; 3];
    for p in points.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
        for a in 0..3 {
            m[a] = m[a].min(p[a]);
        }
    }
    if m.iter().all(|v| v.is_finite()) {
        m
    } else {
        [0.0; 3]
    }
}

/// Feeds `input` through `estimator` (which must have been `begin`-ed): a cloud's points, or a
/// depth frame's masked pixels and then, with `skin`, the skin ring around the mask
/// ([`crate::skin_ring`]; a cloud has none, the paper mode takes none).
pub fn feed(
    estimator: &mut Estimator<Vec<Voxel>>,
    input: &Input,
    skin: Option<RingSpec>,
) -> Result<(), Error> {
    match input {
        Input::Cloud(points) => {
            for p in points {
                estimator.push_point(*p);
            }
        }
        Input::Depth {
            depth,
            mask,
            intrinsics,
        } => {
            // The runs of masked pixels, through `push_depth_run`: the same points in the same
            // order as whole rows through `push_depth_row`, so the same estimate bit for bit
            // (tests/pipeline.rs checks it), without the kernel looking at every unmasked
            // pixel (docs/BENCHMARKS.md: 0.1-0.5 ms per 848 x 480 frame).
            let w = depth.width as usize;
            let mut fed = Ok(());
            masked_runs(&mask.data, w, |v, u0, u1| {
                if fed.is_ok() {
                    fed = estimator.push_depth_run(
                        intrinsics,
                        v as u16,
                        u0 as u16,
                        &depth.data[v * w + u0..v * w + u1],
                    );
                }
            });
            fed?;
            if let Some(spec) = skin {
                feed_skin(estimator, input, spec)?;
            }
        }
    }
    Ok(())
}

/// Feeds a depth frame's skin ring `spec` ([`crate::skin_ring`]) through `estimator`, after
/// its masked pixels; nothing for a cloud, nor in the paper mode (which does not use it).
pub fn feed_skin(
    estimator: &mut Estimator<Vec<Voxel>>,
    input: &Input,
    spec: RingSpec,
) -> Result<(), Error> {
    if estimator.config().mode == Mode::Paper {
        return Ok(());
    }
    let Input::Depth {
        depth,
        mask,
        intrinsics,
    } = input
    else {
        return Ok(());
    };
    let w = depth.width as usize;
    for (v, u0, u1) in ring_runs(depth, mask, intrinsics, spec) {
        estimator.push_skin_run(
            intrinsics,
            v as u16,
            u0 as u16,
            &depth.data[v * w + u0..v * w + u1],
        )?;
    }
    Ok(())
}

/// The skin ring `spec` of a depth input as the kernel receives it with
/// [`feed_skin`]: every ring pixel deprojected (camera frame, mm, Eq. 1). None for a cloud,
/// without a ring, or in the paper mode (which takes none).
pub fn skin_points_of(input: &Input, config: &Config, spec: Option<RingSpec>) -> Vec<[f32; 3]> {
    let (
        Some(spec),
        Input::Depth {
            depth,
            mask,
            intrinsics,
        },
    ) = (spec, input)
    else {
        return Vec::new();
    };
    if config.mode == Mode::Paper {
        return Vec::new();
    }
    let w = depth.width as usize;
    ring_runs(depth, mask, intrinsics, spec)
        .into_iter()
        .flat_map(|(v, u0, u1)| (u0..u1).map(move |u| (v, u)))
        .map(|(v, u)| {
            let z_mm = f32::from(depth.data[v * w + u]) * intrinsics.depth_unit_mm;
            intrinsics.deproject(u as f32, v as f32, z_mm)
        })
        .collect()
}

/// Calls `run(row, u_start, u_end)` for every run of consecutive nonzero mask bytes of a
/// `width`-pixel-wide mask, row by row (a `width` of 0 has none). Zero bytes are skipped 16 at
/// a time, so a mostly empty frame costs about one comparison per 16 pixels.
pub fn masked_runs(mask: &[u8], width: usize, mut run: impl FnMut(usize, usize, usize)) {
    const CHUNK: usize = 16;
    if width == 0 {
        return;
    }
    for (v, row) in mask.chunks_exact(width).enumerate() {
        let mut u = 0;
        while u < width {
            while let Some(chunk) = row.get(u..u + CHUNK) {
                // (`get` gave exactly CHUNK bytes; the fallback only keeps this panic-free.)
                if u128::from_ne_bytes(chunk.try_into().unwrap_or([1; CHUNK])) != 0 {
                    break;
                }
                u += CHUNK;
            }
            while u < width && row[u] == 0 {
                u += 1;
            }
            if u == width {
                break;
            }
            let start = u;
            while u < width && row[u] != 0 {
                u += 1;
            }
            run(v, start, u);
        }
    }
}

/// Resolves the anchor: Open3D anchoring needs the cloud's min bound.
pub fn resolve_anchor(config: &Config, input: &Input) -> Config {
    match (config.anchor, input) {
        (Anchor::Open3d { .. }, Input::Cloud(points)) => Config {
            anchor: Anchor::Open3d {
                min_bound_mm: min_bound(points),
            },
            ..*config
        },
        _ => *config,
    }
}

/// Runs the whole pipeline on one loaded input, with the skin ring `skin` for a depth frame
/// (see [`feed`]).
pub fn estimate(
    input: &Input,
    config: &Config,
    capacity: Option<usize>,
    skin: Option<RingSpec>,
) -> (Result<Estimate, Error>, Timing) {
    estimate_traced(input, config, capacity, skin, None)
}

/// [`estimate`], handing the traced contour points (camera frame, mm) to `contour`.
pub fn estimate_traced(
    input: &Input,
    config: &Config,
    capacity: Option<usize>,
    skin: Option<RingSpec>,
    contour: Option<&mut Vec<[f32; 3]>>,
) -> (Result<Estimate, Error>, Timing) {
    let config = resolve_anchor(config, input);
    let mut est = Estimator::from_storage(storage_for(input, capacity));
    let t0 = Instant::now();
    let fed = est.begin(&config).and_then(|_| feed(&mut est, input, skin));
    let t1 = Instant::now();
    let result = match contour {
        Some(out) => {
            let mut sink = |p: [f32; 3]| out.push(p);
            fed.and_then(|_| est.finish_traced(Some(&mut sink)))
        }
        None => fed.and_then(|_| est.finish()),
    };
    let t2 = Instant::now();
    let voxel_us = (t1 - t0).as_secs_f64() * 1e6;
    let fit_us = (t2 - t1).as_secs_f64() * 1e6;
    (
        result,
        Timing {
            voxel_us,
            fit_us,
            total: voxel_us + fit_us,
        },
    )
}

/// The input's points as the kernel sees them before down-sampling (deprojected for a depth
/// frame), mm.
pub fn points_of(input: &Input, config: &Config) -> Vec<[f32; 3]> {
    match input {
        Input::Cloud(p) => p.clone(),
        Input::Depth { .. } => {
            let mut est = Estimator::from_storage(storage_for(input, None));
            let raw = Config {
                voxel_mm: 0.0,
                ..*config
            };
            if est
                .begin(&raw)
                .and_then(|_| feed(&mut est, input, None))
                .is_err()
            {
                return Vec::new();
            }
            let mut g = est.grid().clone();
            g.finalize();
            g.points().collect()
        }
    }
}
