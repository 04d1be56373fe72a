//! The `mouthpose` subcommands. Each is a thin layer: read, call the kernel, print.

pub mod device_sim;
pub mod eval;
pub mod fit;
pub mod options;
pub mod ports;
pub mod relay;
pub mod stream;
pub mod voxel;
