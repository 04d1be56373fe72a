//! # mouthpose-tests
//!
//! An independent `f64`, `std` reference implementation of the numerics in `mouthpose-kernel`,
//! plus the property suites (in `tests/tests/`) that hold the kernel to it.
//!
//! The reference is written separately from the kernel on purpose: it uses different
//! algorithms where that is possible (dense `DMatrix` SVDs instead of streamed moments, a
//! `HashMap` instead of an open-addressing table, Levenberg-Marquardt with exact foot points
//! instead of whatever the kernel refines with), so that a shared mistake is unlikely.
//! Nothing here depends on the kernel crate; only the integration tests do.
//!
//! - [`voxel`]: Open3D `voxel_down_sample` semantics, and the world-anchored grid.
//! - [`camera`]: pinhole deprojection (paper Eq. 1).
//! - [`plane`]: total-least-squares plane and the paper's `z = a x + b y + c` regression.
//! - [`quadric`]: least-squares quadric surface with RMSE, MAE and R^2.
//! - [`circle`], [`ellipse`]: geometric (orthogonal-distance) fits in 2D.
//! - [`pose`]: Euler ZYX angles and angles between unit vectors.
//! - [`tolerance`]: every tolerance the suites use, in one table, with the reason for each.
//! - [`gen`]: proptest strategies for bounded, realistic inputs and for edge cases.
//!
//! ## Running the suites
//! `cargo test -p mouthpose-tests` runs every suite with moderate case counts (seconds in a
//! debug build). For a deeper search set `MOUTHPOSE_PROPTEST_CASES`, e.g.
//! `MOUTHPOSE_PROPTEST_CASES=4000 cargo test --release -p mouthpose-tests --no-fail-fast`.
//! Failing inputs are shrunk, printed and persisted next to each suite
//! (`tests/tests/<suite>.proptest-regressions`), so a failure replays first on every later run.
#![deny(unsafe_code)]
// Per-axis loops over several parallel arrays read better indexed than zipped.
#![allow(clippy::needless_range_loop)]
#![warn(missing_docs)]

pub mod camera;
pub mod circle;
pub mod ellipse;
pub mod error;
pub mod gen;
mod lm;
pub mod plane;
pub mod pose;
pub mod quadric;
pub mod tolerance;
pub mod voxel;

pub use error::RefError;
