//! Voxel down-sampling by averaging, with Open3D's `voxel_down_sample` semantics.
//!
//! Open3D (`PointCloud::VoxelDownSample`, double precision throughout):
//! `voxel_min_bound = min_bound - voxel/2`, `ref_coord = (p - voxel_min_bound) / voxel`,
//! `index = floor(ref_coord)` per axis; each occupied voxel becomes the mean of its points.
//! The world-anchored variant uses `index = floor(p / voxel)`.
//!
//! This module uses a plain `HashMap` keyed by `i64` indices and `f64` sums, and returns the
//! voxels sorted lexicographically by index, so that its output can be compared as a set.

use std::collections::HashMap;

/// A voxel index (per axis, `floor` of the fractional index).
pub type Index3 = [i64; 3];

/// One occupied voxel of the reference output.
#[derive(Debug, Clone, PartialEq)]
pub struct RefVoxel {
    /// Integer voxel index.
    pub index: Index3,
    /// Mean of the member points, millimetres.
    pub centroid_mm: [f64; 3],
    /// Number of member points.
    pub count: usize,
}

/// Per-axis minimum of a cloud (`None` for an empty cloud).
pub fn min_bound(points: &[[f64; 3]]) -> Option<[f64; 3]> {
    let first = *points.first()?;
    Some(points.iter().fold(first, |m, p| {
        [m[0].min(p[0]), m[1].min(p[1]), m[2].min(p[2])]
    }))
}

/// Open3D's grid anchor: `min_bound - voxel/2` on every axis.
pub fn open3d_anchor(min_bound_mm: [f64; 3], voxel_mm: f64) -> [f64; 3] {
    let h = voxel_mm / 2.0;
    [
        min_bound_mm[0] - h,
        min_bound_mm[1] - h,
        min_bound_mm[2] - h,
    ]
}

/// The fractional voxel coordinate `(p - anchor) / voxel` (Open3D's `ref_coord`).
pub fn fractional_index(p_mm: [f64; 3], anchor_mm: [f64; 3], voxel_mm: f64) -> [f64; 3] {
    [
        (p_mm[0] - anchor_mm[0]) / voxel_mm,
        (p_mm[1] - anchor_mm[1]) / voxel_mm,
        (p_mm[2] - anchor_mm[2]) / voxel_mm,
    ]
}

/// The integer voxel index of a point: `floor` of [`fractional_index`].
pub fn index_of(p_mm: [f64; 3], anchor_mm: [f64; 3], voxel_mm: f64) -> Index3 {
    fractional_index(p_mm, anchor_mm, voxel_mm).map(|f| f.floor() as i64)
}

/// Distance, in voxel units, from a point to the nearest voxel face on any axis:
/// `min over axes of |f - round(f)|` of the fractional index. Used to keep generated test
/// points away from faces where `f32` and `f64` can disagree on membership.
pub fn boundary_distance(p_mm: [f64; 3], anchor_mm: [f64; 3], voxel_mm: f64) -> f64 {
    fractional_index(p_mm, anchor_mm, voxel_mm)
        .iter()
        .map(|f| (f - f.round()).abs())
        .fold(f64::INFINITY, f64::min)
}

/// Down-samples with an explicit grid anchor: `index = floor((p - anchor) / voxel)`.
///
/// `voxel_mm` must be positive and finite; non-finite points are skipped (Open3D would
/// produce garbage indices for them; the kernel counts them separately).
pub fn down_sample_anchored(
    points: &[[f64; 3]],
    voxel_mm: f64,
    anchor_mm: [f64; 3],
) -> Vec<RefVoxel> {
    assert!(
        voxel_mm > 0.0 && voxel_mm.is_finite(),
        "voxel size must be > 0"
    );
    let mut acc: HashMap<Index3, ([f64; 3], usize)> = HashMap::new();
    for p in points.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
        let e = acc
            .entry(index_of(*p, anchor_mm, voxel_mm))
            .or_insert(([0.0; 3], 0));
        for (s, v) in e.0.iter_mut().zip(p) {
            *s += v;
        }
        e.1 += 1;
    }
    let mut out: Vec<RefVoxel> = acc
        .into_iter()
        .map(|(index, (sum, count))| RefVoxel {
            index,
            centroid_mm: sum.map(|s| s / count as f64),
            count,
        })
        .collect();
    out.sort_by_key(|v| v.index);
    out
}

/// Open3D `voxel_down_sample`: the grid is anchored at the cloud's own `min_bound - voxel/2`.
pub fn voxel_down_sample(points: &[[f64; 3]], voxel_mm: f64) -> Vec<RefVoxel> {
    match min_bound(points) {
        None => Vec::new(),
        Some(mb) => down_sample_anchored(points, voxel_mm, open3d_anchor(mb, voxel_mm)),
    }
}

/// World-anchored grid: `index = floor(p / voxel)`.
pub fn down_sample_world(points: &[[f64; 3]], voxel_mm: f64) -> Vec<RefVoxel> {
    down_sample_anchored(points, voxel_mm, [0.0; 3])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_grid_floors_negative_coordinates_down() {
        let v = down_sample_world(
            &[[-0.5, 0.0, 0.25], [-0.1, 0.9, 0.75], [0.0, 0.0, 0.0]],
            1.0,
        );
        assert_eq!(v.len(), 2);
        assert_eq!(v[0].index, [-1, 0, 0]);
        assert_eq!(v[0].count, 2);
        assert_eq!(v[0].centroid_mm, [-0.3, 0.45, 0.5]);
        assert_eq!(v[1].index, [0, 0, 0]);
        assert_eq!(v[1].centroid_mm, [0.0; 3]);
    }

    #[test]
    fn open3d_anchor_puts_the_min_point_in_the_middle_of_voxel_zero() {
        // min bound (10, 20, 30), voxel 2: anchor (9, 19, 29). x = 10.9 is still voxel 0,
        // x = 11.0 starts voxel 1.
        let pts = [
            [10.0, 20.0, 30.0],
            [10.9, 20.0, 30.0],
            [11.0, 20.0, 30.0],
            [13.5, 23.0, 31.0],
        ];
        let v = voxel_down_sample(&pts, 2.0);
        let idx: Vec<Index3> = v.iter().map(|v| v.index).collect();
        assert_eq!(idx, vec![[0, 0, 0], [1, 0, 0], [2, 2, 1]]);
        assert_eq!(v[0].count, 2);
        assert!((v[0].centroid_mm[0] - 10.45).abs() < 1e-12);
        assert_eq!(
            fractional_index(pts[0], open3d_anchor([10.0, 20.0, 30.0], 2.0), 2.0),
            [0.5; 3]
        );
    }

    #[test]
    fn counts_add_up_and_output_is_sorted() {
        let pts: Vec<[f64; 3]> = (0..1000)
            .map(|i| {
                [
                    (i % 7) as f64 * 0.37,
                    (i % 11) as f64 * 0.53,
                    300.0 + (i % 13) as f64,
                ]
            })
            .collect();
        let v = voxel_down_sample(&pts, 1.0);
        assert_eq!(v.iter().map(|v| v.count).sum::<usize>(), 1000);
        assert!(v.windows(2).all(|w| w[0].index < w[1].index));
    }

    #[test]
    fn empty_and_non_finite_inputs() {
        assert!(voxel_down_sample(&[], 1.0).is_empty());
        let v = down_sample_world(&[[f64::NAN, 0.0, 0.0], [1.5, 1.5, 1.5]], 1.0);
        assert_eq!(
            v,
            vec![RefVoxel {
                index: [1, 1, 1],
                centroid_mm: [1.5; 3],
                count: 1
            }]
        );
    }

    #[test]
    fn boundary_distance_is_zero_on_faces_and_half_in_the_middle() {
        assert_eq!(boundary_distance([3.0, 0.5, 0.5], [0.0; 3], 1.0), 0.0);
        assert_eq!(boundary_distance([0.5, 1.5, 2.5], [0.0; 3], 1.0), 0.5);
    }
}
