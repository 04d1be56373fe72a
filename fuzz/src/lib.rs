//! Shared harness code for the fuzz targets in `fuzz_targets/`.
//!
//! - [`input`]: the structured inputs (`arbitrary`) of the numeric targets, and how they turn
//!   into clouds, configurations and depth runs.
//! - [`framing`]: an independent COBS + CRC framer, so a harness can put any message bytes into
//!   an intact frame.
//! - [`scene`]: a small parametric mouth (lip ring on a bowl, cavity behind the opening), so that
//!   the numeric targets reach the fits and not only the early errors.
//! - [`check`]: the assertions the targets share (finite estimates, counted passes).
//! - [`seed`]: writes inputs in `arbitrary`'s byte format, for the named seed corpora (the
//!   generator is the test `seeds::corpus_is_up_to_date`).
//!
//! Nothing here runs libFuzzer: the targets do.

pub mod check;
pub mod framing;
pub mod input;
pub mod scene;
pub mod seed;

#[cfg(test)]
mod seeds;
