//! Puts `memory.x` where the linker finds it and passes cortex-m-rt's and defmt's linker
//! scripts (`-Tlink.x -Tdefmt.x`), as the embassy and RTIC examples do.
//!
//! Also passes the voxel grid capacity to the crate: `MOUTHPOSE_FW_GRID_CELLS` (cells, default
//! 4096), e.g. `MOUTHPOSE_FW_GRID_CELLS=2048 cargo build --release` (`main.rs`, `GRID_CELLS`).

use std::env;
use std::fs;
use std::path::PathBuf;

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("OUT_DIR is set by cargo"));
    fs::copy("memory.x", out.join("memory.x")).expect("copy memory.x to OUT_DIR");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=build.rs");

    const CELLS_VAR: &str = "MOUTHPOSE_FW_GRID_CELLS";
    println!("cargo:rerun-if-env-changed={CELLS_VAR}");
    let cells = env::var(CELLS_VAR).unwrap_or_else(|_| "4096".to_owned());
    match cells.parse::<u32>() {
        Ok(n) if (64..=65_536).contains(&n) => {}
        _ => panic!("{CELLS_VAR}={cells:?}: expected a number of voxel cells, 64..=65536"),
    }
    println!("cargo:rustc-env={CELLS_VAR}={cells}");
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
    println!("cargo:rustc-link-arg-bins=-Tdefmt.x");
}
