//! The kernel's streaming voxel grid against the `f64` Open3D reference.
//!
//! Set equality (same indices, same counts, centroids within
//! [`tolerance::voxel_centroid_mm`]) is exact except for one documented allowance: points
//! within [`tolerance::VOXEL_BOUNDARY_BAND_VOXELS`] of a voxel face (on the `f64` fractional
//! index) are removed from the generated cloud first, because `f32` and `f64` may legitimately
//! put them on different sides of the face.

// Per-axis loops over several parallel arrays read better indexed than zipped.
#![allow(clippy::needless_range_loop)]

use mouthpose_kernel::voxel::{Anchor, GridStats, Voxel, VoxelGrid, MAX_PROBES};
use mouthpose_kernel::Error;
use mouthpose_tests::gen::{all_to_f64, cloud, to_f64, voxel_mm};
use mouthpose_tests::tolerance::{self, VOXEL_BOUNDARY_BAND_VOXELS};
use mouthpose_tests::voxel::{self as refv, RefVoxel};
use proptest::prelude::*;

/// The two anchorings under test, with the reference anchor that matches each.
#[derive(Debug, Clone, Copy)]
enum Mode {
    World,
    Open3d,
}

fn modes() -> impl Strategy<Value = Mode> {
    prop_oneof![Just(Mode::World), Just(Mode::Open3d)]
}

/// Grid storage with room for every point at most half full (so the bounded probe sequence
/// never runs out on a table that still has space).
fn grid_for(n_points: usize) -> VoxelGrid<Vec<Voxel>> {
    VoxelGrid::from_storage(vec![Voxel::EMPTY; 2 * n_points + 16])
}

fn min_bound_f32(pts: &[[f32; 3]]) -> [f32; 3] {
    pts.iter().fold([f32::INFINITY; 3], |m, p| {
        [m[0].min(p[0]), m[1].min(p[1]), m[2].min(p[2])]
    })
}

fn kernel_anchor(mode: Mode, pts: &[[f32; 3]]) -> Anchor {
    match mode {
        Mode::World => Anchor::World,
        Mode::Open3d => Anchor::Open3d {
            min_bound_mm: min_bound_f32(pts),
        },
    }
}

fn reference(mode: Mode, pts: &[[f64; 3]], v: f64) -> Vec<RefVoxel> {
    match mode {
        Mode::World => refv::down_sample_world(pts, v),
        Mode::Open3d => refv::voxel_down_sample(pts, v),
    }
}

/// Removes points within the boundary band. For the Open3D anchoring the anchor depends on the
/// cloud's min bound, which removing points can change, so it repeats until nothing moves
/// (the set only shrinks, so this terminates).
fn away_from_faces(mode: Mode, mut pts: Vec<[f32; 3]>, v: f64) -> Vec<[f32; 3]> {
    loop {
        let anchor = match mode {
            Mode::World => [0.0; 3],
            Mode::Open3d => match refv::min_bound(&all_to_f64(&pts)) {
                Some(mb) => refv::open3d_anchor(mb, v),
                None => return pts,
            },
        };
        let before = pts.len();
        pts.retain(|p| {
            refv::boundary_distance(to_f64(*p), anchor, v) >= VOXEL_BOUNDARY_BAND_VOXELS
        });
        if pts.len() == before {
            return pts;
        }
    }
}

/// Asserts that kernel voxels and reference voxels are equal as sets.
fn assert_same_set(kernel: &[Voxel], reference: &[RefVoxel], v: f64) -> Result<(), TestCaseError> {
    prop_assert_eq!(kernel.len(), reference.len(), "number of voxels");
    // Both are sorted by index; compare pairwise.
    for (k, r) in kernel.iter().zip(reference) {
        let key = k.key().map(i64::from);
        prop_assert_eq!(key, r.index, "voxel index");
        prop_assert_eq!(
            usize::from(k.count()),
            r.count,
            "count in voxel {:?}",
            r.index
        );
        let c = k.centroid_mm();
        let tol = tolerance::voxel_centroid_mm(r.count, v);
        for a in 0..3 {
            let d = (f64::from(c[a]) - r.centroid_mm[a]).abs();
            prop_assert!(
                d <= tol,
                "centroid axis {} of voxel {:?}: kernel {} ref {} (|d| = {:e} > {:e})",
                a,
                r.index,
                c[a],
                r.centroid_mm[a],
                d,
                tol
            );
        }
    }
    Ok(())
}

fn stats_add_up(s: GridStats) -> bool {
    s.pushed == s.accepted + s.non_finite + s.out_of_range + s.dropped_full + s.saturated
}

proptest! {
    #![proptest_config(ProptestConfig { cases: mouthpose_tests::gen::cases(96), ..ProptestConfig::default() })]

    /// The kernel's voxels equal Open3D's (or the world grid's) as sets.
    #[test]
    fn kernel_voxels_equal_reference_as_sets(pts in cloud(1..=3000), v in voxel_mm(), mode in modes()) {
        let vf = f64::from(v);
        let pts = away_from_faces(mode, pts, vf);
        prop_assume!(!pts.is_empty());
        let mut g = grid_for(pts.len());
        g.reset(v, kernel_anchor(mode, &pts)).unwrap();
        for p in &pts {
            g.push(*p);
        }
        prop_assert_eq!(g.check_capacity(), Ok(()));
        let s = g.stats();
        prop_assert_eq!(s, GridStats { pushed: pts.len() as u32, accepted: pts.len() as u32, ..GridStats::default() });
        let want = reference(mode, &all_to_f64(&pts), vf);
        assert_same_set(g.finalize(), &want, vf)?;
    }

    /// Permuting the input changes neither indices nor counts, and centroids only by rounding.
    #[test]
    fn input_order_does_not_change_the_output(
        (pts, shuffled) in cloud(1..=1500).prop_flat_map(|p| (Just(p.clone()), Just(p).prop_shuffle())),
        v in voxel_mm(),
        mode in modes(),
    ) {
        let anchor = kernel_anchor(mode, &pts);
        let run = |input: &[[f32; 3]]| {
            let mut g = grid_for(input.len());
            g.reset(v, anchor).unwrap();
            input.iter().for_each(|p| g.push(*p));
            g.finalize().to_vec()
        };
        let (a, b) = (run(&pts), run(&shuffled));
        prop_assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            prop_assert_eq!(x.key(), y.key());
            prop_assert_eq!(x.count(), y.count());
            let tol = tolerance::voxel_centroid_mm(usize::from(x.count()), f64::from(v));
            for ax in 0..3 {
                // Each run is within `tol` of the exact mean, so two runs are within 2 tol.
                let d = (f64::from(x.centroid_mm()[ax]) - f64::from(y.centroid_mm()[ax])).abs();
                prop_assert!(d <= 2.0 * tol, "voxel {:?} axis {}: {:e}", x.key(), ax, d);
            }
        }
    }

    /// Every pushed point is accounted for: non-finite and out-of-range points are counted
    /// exactly, the rest accepted.
    #[test]
    fn stats_add_up_with_bad_points_mixed_in(
        pts in cloud(1..=500),
        bad in prop::collection::vec((0usize..3, 0usize..3), 0..40),
        v in voxel_mm(),
    ) {
        let mut g = grid_for(pts.len());
        g.reset(v, Anchor::World).unwrap();
        let (mut nf, mut far) = (0u32, 0u32);
        let mut bad = bad.into_iter();
        for (i, p) in pts.iter().enumerate() {
            g.push(*p);
            if i % 7 == 0 {
                if let Some((kind, axis)) = bad.next() {
                    let mut q = *p;
                    match kind {
                        0 => { q[axis] = f32::NAN; nf += 1; }
                        1 => { q[axis] = if axis == 0 { f32::INFINITY } else { f32::NEG_INFINITY }; nf += 1; }
                        // 1e6 mm / 3 mm = 333,333 voxels: beyond an i16 index at every tested size.
                        _ => { q[axis] = if axis == 1 { -1.0e6 } else { 1.0e6 }; far += 1; }
                    }
                    g.push(q);
                }
            }
        }
        let s = g.stats();
        prop_assert!(stats_add_up(s), "{:?}", s);
        prop_assert_eq!(s.non_finite, nf);
        prop_assert_eq!(s.out_of_range, far);
        prop_assert_eq!(s.dropped_full, 0);
        prop_assert_eq!(s.accepted, pts.len() as u32);
        prop_assert_eq!(s.pushed, pts.len() as u32 + nf + far);
    }

    /// A grid smaller than the number of distinct voxels keeps the first `capacity` voxels in
    /// input order, reports exactly how many points it dropped, and still agrees with the
    /// reference on the voxels it kept. (Capacity <= MAX_PROBES, so a probe sequence always
    /// covers the whole table and what is kept is determined by the input order alone.)
    #[test]
    fn overflow_reports_the_exact_dropped_count(
        pts in cloud(50..=1500),
        cap in 1usize..=MAX_PROBES,
        v in voxel_mm(),
        mode in modes(),
    ) {
        let vf = f64::from(v);
        let pts = away_from_faces(mode, pts, vf);
        let p64 = all_to_f64(&pts);
        let anchor = match mode {
            Mode::World => [0.0; 3],
            Mode::Open3d => refv::open3d_anchor(refv::min_bound(&p64).unwrap(), vf),
        };
        // The first `cap` distinct voxels in input order, and the points outside them.
        let mut kept: Vec<refv::Index3> = Vec::new();
        let mut expected_dropped = 0u32;
        let mut kept_points = Vec::new();
        for p in &p64 {
            let k = refv::index_of(*p, anchor, vf);
            if kept.contains(&k) {
                kept_points.push(*p);
            } else if kept.len() < cap {
                kept.push(k);
                kept_points.push(*p);
            } else {
                expected_dropped += 1;
            }
        }
        prop_assume!(expected_dropped > 0);
        let mut g = VoxelGrid::from_storage(vec![Voxel::EMPTY; cap]);
        g.reset(v, kernel_anchor(mode, &pts)).unwrap();
        pts.iter().for_each(|p| g.push(*p));
        prop_assert_eq!(
            g.check_capacity(),
            Err(Error::CapacityExceeded { capacity: cap as u32, dropped: expected_dropped })
        );
        let s = g.stats();
        prop_assert!(stats_add_up(s), "{:?}", s);
        prop_assert_eq!(s.accepted as usize, kept_points.len());
        let want = refv::down_sample_anchored(&kept_points, vf, anchor);
        assert_same_set(g.finalize(), &want, vf)?;
    }
}

/// Edge cases with their own inputs: empty, a single point, exactly one full voxel, a point on
/// a face (the reference's convention: faces belong to the upper voxel).
#[test]
fn edge_cases() {
    // Empty grid.
    let mut g = grid_for(4);
    g.reset(1.0, Anchor::World).unwrap();
    assert!(g.finalize().is_empty());
    assert_eq!(g.check_capacity(), Ok(()));

    // A single point is its own centroid, in voxel 0 of the Open3D grid.
    let p = [12.25f32, -3.5, 321.0];
    let mut g = grid_for(1);
    g.reset(2.0, Anchor::Open3d { min_bound_mm: p }).unwrap();
    g.push(p);
    let out = g.finalize();
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].key(), [0, 0, 0]);
    assert_eq!(out[0].centroid_mm(), p);
    assert_eq!(
        refv::voxel_down_sample(&[to_f64(p)], 2.0)[0].index,
        [0, 0, 0]
    );

    // Points exactly on a face (exactly representable: multiples of 0.5 at v = 0.5) go to the
    // upper voxel in both implementations.
    let pts = [[250.0f32, 0.5, -1.0], [250.25, 0.75, -0.75]];
    let mut g = grid_for(2);
    g.reset(0.5, Anchor::World).unwrap();
    pts.iter().for_each(|p| g.push(*p));
    let want = refv::down_sample_world(&all_to_f64(&pts), 0.5);
    assert_eq!(want.len(), 1);
    assert_eq!(want[0].index, [500, 1, -2]);
    assert_same_set(g.finalize(), &want, 0.5).unwrap();
}
