//! The `mouthpose` subcommands. Each is a thin layer: read, call the kernel, print.

pub mod eval;
pub mod fit;
pub mod options;
pub mod voxel;
