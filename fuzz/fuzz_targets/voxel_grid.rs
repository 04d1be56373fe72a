//! `voxel_grid`: arbitrary points (NaN, infinities, 1e38, dense clusters) into the streaming
//! voxel grid, with any voxel size, anchoring and capacity.
//!
//! Asserts:
//! - `reset` accepts exactly the sizes `validate_voxel_mm` accepts (and finite anchors);
//! - point counts add up: `pushed = accepted + non_finite + out_of_range + dropped_full +
//!   saturated`, the non-finite count is exact, and the finished cells hold `accepted` points;
//! - outputs are finite, sorted by key without duplicates, each centroid within its voxel, and
//!   with down-sampling off the points come back bit for bit in input order;
//! - differential check against the `f64` reference (`mouthpose_tests::voxel`) on the points
//!   whose voxel `f32` and `f64` cannot disagree about: the same voxels with the same counts and
//!   centroids within a rounding bound, the same out-of-range count, and a grid that runs out of
//!   probes drops whole voxels only (the dropped count is the missing voxels' points).
#![no_main]
// Per-axis loops over several parallel arrays read better indexed than zipped.
#![allow(clippy::needless_range_loop)]

use libfuzzer_sys::fuzz_target;
use mouthpose_fuzz::input::{cloud, VoxelInput};
use mouthpose_kernel::voxel::{validate_voxel_mm, Anchor, Voxel, VoxelGrid};
use mouthpose_tests::voxel::down_sample_anchored;

const EPS: f64 = f32::EPSILON as f64;

/// The kernel's grid origin for `anchor`, computed as the kernel does (in f32).
fn origin_mm(anchor: Anchor, voxel_mm: f32) -> [f32; 3] {
    match anchor {
        Anchor::World => [0.0; 3],
        Anchor::Open3d { min_bound_mm } => {
            let h = voxel_mm * 0.5;
            min_bound_mm.map(|m| m - h)
        }
    }
}

/// Where the f64 reference puts a point: `Some(index)` when f32 cannot disagree (the
/// fractional index is farther than its rounding bound from every integer), else `None`.
fn classify(p: [f32; 3], origin: [f32; 3], v: f32) -> Option<[i64; 3]> {
    let mut idx = [0i64; 3];
    for a in 0..3 {
        let f = (f64::from(p[a]) - f64::from(origin[a])) / f64::from(v);
        // f32 rounds p - origin and the quotient: each <= half an ulp, relative.
        let band = 4.0 * EPS * f.abs() + 1e-9;
        let fl = f.floor();
        if f - fl < band || fl + 1.0 - f < band {
            return None;
        }
        idx[a] = fl as i64;
    }
    Some(idx)
}

fn in_i16(idx: [i64; 3]) -> bool {
    idx.iter()
        .all(|&i| (i64::from(i16::MIN)..=i64::from(i16::MAX)).contains(&i))
}

fuzz_target!(|input: VoxelInput| {
    let pts = cloud(&input.points);
    let v = input.voxel.mm();
    let anchor = input.anchor.anchor(&pts);
    let mut g = VoxelGrid::from_storage(vec![Voxel::EMPTY; input.cells()]);
    let reset = g.reset(v, anchor);
    let anchor_ok = match anchor {
        Anchor::World => true,
        Anchor::Open3d { min_bound_mm } => min_bound_mm.iter().all(|m| m.is_finite()),
    };
    match validate_voxel_mm(v) {
        Err(e) => {
            assert_eq!(reset, Err(e), "reset and validate disagree for {v}");
            return;
        }
        Ok(()) if !anchor_ok => {
            assert!(reset.is_err(), "non-finite anchor accepted: {anchor:?}");
            return;
        }
        Ok(()) => assert_eq!(reset, Ok(()), "valid voxel size {v} rejected"),
    }
    for p in &pts {
        g.push(*p);
    }
    let s = g.stats();
    let finite: Vec<[f32; 3]> = pts
        .iter()
        .copied()
        .filter(|p| p.iter().all(|c| c.is_finite()))
        .collect();
    assert_eq!(s.pushed as usize, pts.len());
    assert_eq!(s.non_finite as usize, pts.len() - finite.len(), "{s:?}");
    assert_eq!(
        s.pushed,
        s.accepted + s.non_finite + s.out_of_range + s.dropped_full + s.saturated,
        "counts do not add up: {s:?}"
    );
    assert_eq!(g.check_capacity().is_err(), s.dropped_full > 0);
    let cells = g.finalize().to_vec();
    assert!(cells.len() <= g.capacity());
    let held: u64 = cells.iter().map(|c| u64::from(c.count())).sum();
    assert_eq!(
        held,
        u64::from(s.accepted),
        "cells hold {held} points, accepted {}",
        s.accepted
    );
    assert!(
        cells
            .iter()
            .all(|c| c.centroid_mm().iter().all(|x| x.is_finite())),
        "non-finite centroid"
    );

    if v == 0.0 {
        // No down-sampling: every finite point, in order, bit for bit, until the grid is full.
        assert_eq!(s.out_of_range, 0);
        let kept = finite.len().min(g.capacity());
        assert_eq!(cells.len(), kept);
        for (c, p) in cells.iter().zip(&finite) {
            assert_eq!(c.count(), 1);
            assert_eq!(
                c.centroid_mm().map(f32::to_bits),
                p.map(f32::to_bits),
                "raw point changed"
            );
        }
        return;
    }

    let origin = origin_mm(anchor, v);
    let (v64, o64) = (f64::from(v), origin.map(f64::from));
    assert!(
        cells.windows(2).all(|w| w[0].key() < w[1].key()),
        "cells not sorted by key"
    );
    for c in &cells {
        let cen = c.centroid_mm();
        for a in 0..3 {
            let offset = f64::from(c.key()[a]) * v64;
            let corner = o64[a] + offset;
            // The key is the f32 floor of (p - origin) / v: p - origin rounds by half an ulp
            // of itself, so a member may lie that far outside the exact voxel.
            let slack = 4.0 * EPS * (o64[a].abs() + offset.abs() + corner.abs() + v64) + 1e-30;
            let x = f64::from(cen[a]);
            assert!(
                x >= corner - slack && x <= corner + v64 + slack,
                "centroid {cen:?} outside voxel {:?} on axis {a}: corner {corner}, origin {origin:?}, voxel {v} mm",
                c.key()
            );
        }
    }

    // Differential: only points whose voxel f32 and f64 agree on.
    let mut clear = Vec::new();
    let mut far = 0u32;
    for p in &finite {
        if let Some(idx) = classify(*p, origin, v) {
            if in_i16(idx) {
                clear.push(*p);
            } else {
                far += 1;
            }
        }
    }
    let clear64: Vec<[f64; 3]> = clear.iter().map(|p| p.map(f64::from)).collect();
    let want = down_sample_anchored(&clear64, v64, o64);
    let mut g2 = VoxelGrid::from_storage(vec![Voxel::EMPTY; 2 * clear.len() + 16]);
    g2.reset(v, anchor).expect("accepted above");
    let mut far_pushed = 0u32;
    for p in &finite {
        match classify(*p, origin, v) {
            Some(idx) if in_i16(idx) => g2.push(*p),
            Some(_) => {
                g2.push(*p);
                far_pushed += 1;
            }
            None => {}
        }
    }
    let s2 = g2.stats();
    assert_eq!(far_pushed, far);
    assert_eq!(
        s2.out_of_range, far,
        "out-of-range count differs from the reference: {s2:?}"
    );
    let got = g2.finalize();
    let mut missing = 0usize;
    let mut ref_iter = want.iter().peekable();
    for c in got {
        let key = c.key().map(i64::from);
        // Reference voxels before this key are missing from the kernel (dropped whole).
        while ref_iter.peek().is_some_and(|r| r.index < key) {
            missing += ref_iter.next().map_or(0, |r| r.count);
        }
        let r = ref_iter
            .next()
            .unwrap_or_else(|| panic!("kernel voxel {key:?} not in the reference"));
        assert_eq!(r.index, key, "kernel voxel {key:?} not in the reference");
        assert_eq!(usize::from(c.count()), r.count, "count of voxel {key:?}");
        let cen = c.centroid_mm();
        let k = r.count as f64;
        for a in 0..3 {
            let m = r.centroid_mm[a].abs().max(f64::from(cen[a]).abs());
            // Offsets from the corner are below v plus their rounding; a running f32 sum of k
            // of them errs by <= k eps/2 of the partial sums, the rest by a few ulps of m.
            let reach = v64 + 4.0 * EPS * m;
            let tol = 2.0 * EPS * (m + k * reach) + 1e-30;
            let d = (f64::from(cen[a]) - r.centroid_mm[a]).abs();
            assert!(
                d <= tol,
                "centroid axis {a} of voxel {key:?}: {} vs {} (|d| {d:e} > {tol:e})",
                cen[a],
                r.centroid_mm[a]
            );
        }
    }
    missing += ref_iter.map(|r| r.count).sum::<usize>();
    assert_eq!(
        missing, s2.dropped_full as usize,
        "dropped points are not whole voxels: {s2:?}"
    );
});
