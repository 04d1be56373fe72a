//! `pipeline`: arbitrary configurations, intrinsics and grid sizes, an optional mouth scene,
//! then arbitrary points, depth runs, depth rows and skin-ring runs into the `Estimator`, then
//! `finish`.
//!
//! Asserts:
//! - `begin` fails exactly for the configurations `validate_config` rejects;
//! - depth rows, runs and skin-ring runs are refused (typed `InvalidConfig`) exactly when the
//!   intrinsics are invalid or the row or run does not fit the image;
//! - `finish` returns a finite estimate (every field finite and in range, the model matching
//!   the state: a closed mouth a quadric, an opening a conic, the circle exactly for an open
//!   mouth when the state is given or the mode is `paper`; a given state kept, point counts
//!   that only shrink) or a typed error; a grid overflow is `CapacityExceeded` with the
//!   dropped count;
//! - within the iteration caps: libFuzzer's `-timeout` (set by `scripts/fuzz.sh`) turns any
//!   input that runs for seconds into a failure.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mouthpose_fuzz::check::assert_estimate;
use mouthpose_fuzz::input::{cloud, depth_ramp, Item, PipelineInput, PointIn};
use mouthpose_kernel::camera::Intrinsics;
use mouthpose_kernel::error::ConfigError;
use mouthpose_kernel::pipeline::{validate_config, Estimator};
use mouthpose_kernel::state::{StatePolicy, StateSource};
use mouthpose_kernel::voxel::Voxel;
use mouthpose_kernel::Error;

fuzz_target!(|input: PipelineInput| {
    // The point items, resolved in order (steps follow the previous point item).
    let point_items: Vec<PointIn> = input
        .items
        .iter()
        .filter_map(|i| match i {
            Item::Point(p) => Some(*p),
            _ => None,
        })
        .collect();
    let points = cloud(&point_items);
    let scene: Vec<[f32; 3]> = input.scene.map(|m| m.mouth().cloud()).unwrap_or_default();
    let all: Vec<[f32; 3]> = scene.iter().chain(&points).copied().collect();
    let config = input.config(&all);
    let k = input.intrinsics.intrinsics();
    let mut est = Estimator::from_storage(vec![Voxel::EMPTY; input.cells()]);
    match (est.begin(&config), validate_config(&config)) {
        (Ok(()), Ok(())) => {}
        (Err(Error::InvalidConfig(a)), Err(b)) => {
            assert_eq!(a, b);
            return;
        }
        (got, want) => panic!("begin {got:?} but validate_config {want:?} for {config:?}"),
    }
    let mut pushed = 0u32;
    for p in &scene {
        est.push_point(*p);
        pushed += 1;
    }
    let mut next_point = points.iter();
    let k_ok = k.validate();
    for item in &input.items {
        match *item {
            Item::Point(_) => {
                est.push_point(*next_point.next().expect("one point per point item"));
                pushed += 1;
            }
            Item::Run {
                row,
                u_start,
                len,
                depth,
                slope,
            } => {
                let d = depth_ramp(depth, slope, usize::from(len));
                let r = est.push_depth_run(&k, row, u_start, &d);
                if check_run(r, k_ok, &k, row, u_start, d.len()) {
                    pushed += u32::from(len);
                }
            }
            Item::SkinRun {
                row,
                u_start,
                len,
                depth,
                slope,
            } => {
                // Ring pixels are not input: nothing counted.
                let d = depth_ramp(depth, slope, usize::from(len));
                let r = est.push_skin_run(&k, row, u_start, &d);
                check_run(r, k_ok, &k, row, u_start, d.len());
            }
            Item::Row {
                row,
                mask_start,
                mask_len,
                depth,
                slope,
            } => {
                let w = usize::from(k.width);
                if w > 4096 {
                    continue; // keep the rows small; wide images are covered by runs
                }
                let start = usize::from(mask_start).min(w);
                let end = (start + usize::from(mask_len)).min(w);
                let mut mask = vec![0u8; w];
                mask[start..end].fill(1);
                let mut d = vec![0u16; w];
                d[start..end].copy_from_slice(&depth_ramp(depth, slope, end - start));
                let r = est.push_depth_row(&k, row, &d, &mask);
                match (k_ok, row < k.height) {
                    (Err(e), _) => assert_eq!(r, Err(Error::InvalidConfig(e))),
                    (Ok(()), false) => {
                        assert_eq!(r, Err(Error::InvalidConfig(ConfigError::RowShape)))
                    }
                    (Ok(()), true) => {
                        assert_eq!(r, Ok(()));
                        pushed += (end - start) as u32;
                    }
                }
            }
        }
    }
    let stats = est.grid().stats();
    match est.finish() {
        Ok(e) => {
            assert_eq!(stats.dropped_full, 0, "an estimate from an overflowed grid");
            assert_estimate(&e, pushed);
            assert_eq!(e.mode, config.mode);
            if let StatePolicy::Given(s) = config.state {
                assert_eq!((e.state, e.state_source), (s, StateSource::Given), "{e:?}");
            }
        }
        Err(Error::CapacityExceeded { capacity, dropped }) => {
            assert_eq!(capacity as usize, input.cells());
            assert_eq!(dropped, stats.dropped_full);
            assert!(dropped > 0);
        }
        Err(Error::InvalidConfig(c)) => {
            panic!("InvalidConfig({c:?}) from finish after a valid begin")
        }
        Err(_) => assert_eq!(
            stats.dropped_full, 0,
            "an overflowed grid must be CapacityExceeded"
        ),
    }
});

/// A run push's outcome: refused exactly when the intrinsics are invalid (with their error) or
/// the run does not fit the image (`RowShape`), accepted otherwise; returns whether it was.
fn check_run(
    r: Result<(), Error>,
    k_ok: Result<(), ConfigError>,
    k: &Intrinsics,
    row: u16,
    u_start: u16,
    len: usize,
) -> bool {
    let fits = row < k.height && usize::from(u_start) + len <= usize::from(k.width);
    match (k_ok, fits) {
        (Err(e), _) => assert_eq!(r, Err(Error::InvalidConfig(e))),
        (Ok(()), false) => assert_eq!(r, Err(Error::InvalidConfig(ConfigError::RowShape))),
        (Ok(()), true) => assert_eq!(r, Ok(())),
    }
    k_ok.is_ok() && fits
}
