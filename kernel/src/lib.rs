//! # mouthpose-kernel
//!
//! Real-time mouth posture estimation for meal-assisting robots (FP-MODs, Fan et al., Robotica
//! 2025), `no_std`, without an allocator, in bounded memory and bounded time.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod camera;
pub mod error;
pub mod fit;
pub mod voxel;

pub use error::{ConfigError, Degeneracy, Error, Solver};
pub mod geom;
