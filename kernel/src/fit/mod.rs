//! Geometric model fits. Each fit centres (and where it matters scales) its input before
//! accumulating moments, bounds every iterative solver, and returns a typed [`crate::Error`].
//!
//! Inputs are `Clone` iterators of points so that a fit can make several passes over a cloud
//! that lives in the voxel grid, without copying it into a buffer.

pub mod circle;
pub mod ellipse;
pub mod plane;
pub mod quadric;
