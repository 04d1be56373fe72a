//! # mouthpose (host bridge)
//!
//! Thin std layers around `mouthpose-kernel`:
//! - [`io`]: PLY, PNG and intrinsics readers and writers;
//! - [`input`]: what a command-line INPUT is (a cloud, a depth frame, a scene directory);
//! - [`run`]: the kernel in-process, with timing;
//! - [`report`]: JSON and readable output;
//! - [`truth`]: ground truth and errors against it;
//! - [`figure`]: PNG figures: `fit --figure` and `eval`'s plots;
//! - [`synth`]: synthetic D405-like mouth scenes;
//! - [`link`]: the serial link to the device (framing, timeouts, retries);
//! - [`commands`]: `fit`, `voxel`, `eval`, `stream`, `ports`, `device-sim` (and `synth` in
//!   [`synth`]).

pub mod commands;
pub mod export;
pub mod figure;
pub mod input;
pub mod io;
pub mod link;
pub mod report;
pub mod run;
pub mod skin_ring;
pub mod synth;
pub mod truth;
