//! # mouthpose (host bridge)
//!
//! Thin std layers around `mouthpose-kernel`: file readers and writers (`io`), the synthetic
//! scene generator (`synth`) and the command implementations used by the `mouthpose` binary.

pub mod io;
pub mod synth;
