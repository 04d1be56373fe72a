//! File readers and writers.
//!
//! - [`ply`]: point clouds (`.ply`, as Open3D, PCL, CloudCompare and MeshLab write them), in the
//!   camera frame, millimetres.
//! - [`image`]: 16-bit depth frames and mouth masks (`.png`), and RGB figures.
//! - [`intrinsics`]: RealSense-style camera intrinsics (`.json`).
//!
//! Every function returns [`Result`], whose [`IoError`] message starts with the file's path and
//! says what is wrong with it. The items are re-exported here, so callers write
//! `mouthpose::io::read_ply`.

pub mod error;
pub mod image;
pub mod intrinsics;
pub mod ply;

#[cfg(test)]
mod testdir;

pub use error::{IoError, Result};
pub use image::{
    read_depth_frame, read_depth_png, read_mask_png, write_depth_png, write_mask_png,
    write_rgb_png, DepthImage, MaskImage,
};
pub use intrinsics::{read_intrinsics, write_intrinsics};
pub use ply::{read_ply, write_ply, write_ply_colored, PlyFormat};
