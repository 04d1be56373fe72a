//! # mouthpose-kernel
//!
//! Real-time mouth posture estimation for meal-assisting robots (FP-MODs, Fan et al., Robotica
//! 2025), `no_std`, without an allocator, in bounded memory and bounded time.
//!
//! ## Data flow
//! ```text
//! depth rows + mask ─┐
//!                    ├─> camera (deproject) ─> voxel::VoxelGrid ─> robust | paper ─> pose ─> Estimate
//! points ────────────┘   (streaming: only the voxel accumulators are stored)
//! ```
//! [`pipeline::Estimator`] is the one entry point: feed it points ([`pipeline::Estimator::push_point`])
//! or masked depth rows ([`pipeline::Estimator::push_depth_row`]), optionally the skin around
//! the mask ([`pipeline::Estimator::push_skin_run`]), then call
//! [`pipeline::Estimator::finish`] for an [`Estimate`] or a typed [`Error`].
//!
//! ## Modules
//! - [`camera`]: intrinsics and deprojection (Eq. 1), row by row.
//! - [`voxel`]: fixed-capacity streaming voxel down-sampling (world or Open3D anchoring).
//! - [`fit`]: plane (TLS and the paper's regression), quadric surface and metrics, ellipse
//!   (Halir-Flusser direct fit, the paper's conic fit, geometric refinement), circle (Kasa,
//!   Hyper, geometric refinement).
//! - `robust` / `paper`: the two estimation modes (private; chosen by [`estimate::Mode`]).
//! - [`pose`]: posture frame, Euler ZYX, `T_mp` (Eq. 11), angle and Euler deviations.
//! - [`skin`]: the skin ring just outside the mouth mask, as depth-binned plane moments (the
//!   robust mode checks the lips' facing against it and blends it in).
//! - [`skin_curve`]: the ring's curved tangent at the mouth centre from its degree-6 moments
//!   (the robust mode turns its posture by a share of it).
//! - [`state`]: mouth state, given or classified from the geometry.
//! - [`estimate`]: the result type.
//! - `wire`: the serial protocol (COBS + CRC-32 framed postcard messages; `docs/PROTOCOL.md`).
//! - `service`: the device side of that protocol, a transport-agnostic state machine.
//!
//! ## Units
//! Millimetres and radians everywhere; the camera frame is x right, y down, z forward.
//!
//! ## Features
//! - `std`: `std::error::Error` comes through `core::error::Error`; nothing else changes.
//! - `defmt`: `defmt::Format` for public types.
//! - `serde`: `Serialize`/`Deserialize` for configuration, estimates and errors.
//! - `wire` (default): the `wire` and `service` modules; implies `serde`, adds `postcard`.
//! - `trace` (development only; implies `std`): the robust mode prints each cue's normal to
//!   stderr as `TRACE <cue> <x> <y> <z>` lines (`scripts/diag/candidates.py` reads them).
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]
// `!(x > limit)` is deliberate throughout: unlike `x <= limit` it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Small fixed-size numerics read better with explicit axis indices.
#![allow(clippy::needless_range_loop)]

/// `trace_normal!("cue", normal)`: with the `trace` feature, one `TRACE cue x y z` line on
/// stderr (a unit normal, camera frame); without it, nothing: the argument is wrapped in a
/// closure that is never called, so its variables count as used and nothing is evaluated.
#[cfg(feature = "trace")]
macro_rules! trace_normal {
    ($cue:expr, $normal:expr) => {{
        let n: [f32; 3] = $normal;
        std::eprintln!("TRACE {} {} {} {}", $cue, n[0], n[1], n[2]);
    }};
}
#[cfg(not(feature = "trace"))]
macro_rules! trace_normal {
    ($cue:expr, $normal:expr) => {
        let _ = || -> [f32; 3] { $normal };
    };
}

pub mod camera;
pub mod error;
pub mod estimate;
pub mod fit;
pub mod geom;
pub mod math;
mod paper;
pub mod pipeline;
pub mod pose;
mod robust;
#[cfg(feature = "wire")]
pub mod service;
pub mod skin;
pub mod skin_curve;
pub mod state;
pub mod voxel;
#[cfg(feature = "wire")]
pub mod wire;

pub use error::{ConfigError, Degeneracy, Error, Solver};
pub use estimate::{Estimate, Mode, Model};
pub use pipeline::{Config, Estimator};
pub use state::{MouthState, StatePolicy};
