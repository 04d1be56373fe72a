//! Small fixed-size geometry: 3-vectors as `[f32; 3]`, local orthonormal frames, and centred
//! moment accumulation (shift by a reference point first, so f32 sums keep their precision at
//! 200-500 mm from the camera).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::error::{Degeneracy, Error, Solver};

/// Relative tolerance for the symmetric eigen-solver.
pub(crate) const EIGEN_EPS: f32 = 1.0e-7;
/// Iteration cap of the symmetric eigen-solver (3x3 converges in a handful of sweeps).
pub(crate) const EIGEN_MAX_ITER: usize = 64;

/// `a - b`.
#[inline]
pub fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// `a + b`.
#[inline]
pub fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
/// `a * s`.
#[inline]
pub fn scale(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
/// Dot product.
#[inline]
pub fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// Cross product.
#[inline]
pub fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
/// Euclidean length.
#[inline]
pub fn norm(a: [f32; 3]) -> f32 {
    crate::math::sqrt(dot(a, a))
}
/// Unit vector along `a`, or `None` for a (near) zero or non-finite vector.
#[inline]
pub fn normalize(a: [f32; 3]) -> Option<[f32; 3]> {
    let n = norm(a);
    if n.is_finite() && n > 1.0e-20 {
        Some(scale(a, 1.0 / n))
    } else {
        None
    }
}
/// True when every component is finite.
#[inline]
pub fn is_finite3(a: [f32; 3]) -> bool {
    a[0].is_finite() && a[1].is_finite() && a[2].is_finite()
}

/// An orthonormal right-handed frame: `origin_mm` plus axes `x`, `y`, `z` (unit, camera frame).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Frame {
    /// Origin in the camera frame, mm.
    pub origin_mm: [f32; 3],
    /// Local x axis (unit).
    pub x: [f32; 3],
    /// Local y axis (unit).
    pub y: [f32; 3],
    /// Local z axis (unit), `x × y`.
    pub z: [f32; 3],
}

impl Frame {
    /// Builds a frame with `z` along `normal` and `x` as close as possible to `x_hint`
    /// (Gram-Schmidt); falls back to the camera x (or y) axis when the hint is parallel.
    pub fn from_normal(origin_mm: [f32; 3], normal: [f32; 3], x_hint: [f32; 3]) -> Option<Frame> {
        let z = normalize(normal)?;
        let mut x = None;
        for hint in [x_hint, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
            let h = sub(hint, scale(z, dot(hint, z)));
            if norm(h) > 1.0e-3 * norm(hint).max(1.0e-30) {
                x = normalize(h);
                if x.is_some() {
                    break;
                }
            }
        }
        let x = x?;
        let y = cross(z, x);
        Some(Frame { origin_mm, x, y, z })
    }
    /// Camera-frame point to local coordinates (mm).
    #[inline]
    pub fn to_local(&self, p_mm: [f32; 3]) -> [f32; 3] {
        let d = sub(p_mm, self.origin_mm);
        [dot(d, self.x), dot(d, self.y), dot(d, self.z)]
    }
    /// Local coordinates (mm) to a camera-frame point.
    #[inline]
    pub fn to_camera(&self, l_mm: [f32; 3]) -> [f32; 3] {
        add(
            self.origin_mm,
            add(
                add(scale(self.x, l_mm[0]), scale(self.y, l_mm[1])),
                scale(self.z, l_mm[2]),
            ),
        )
    }
    /// Local direction to a camera-frame direction.
    #[inline]
    pub fn dir_to_camera(&self, l: [f32; 3]) -> [f32; 3] {
        add(
            add(scale(self.x, l[0]), scale(self.y, l[1])),
            scale(self.z, l[2]),
        )
    }
}

/// Mean and covariance of a cloud, accumulated relative to the first point.
#[derive(Debug, Clone, Copy)]
pub struct Moments {
    /// Number of points.
    pub count: u32,
    /// Mean point, mm.
    pub mean_mm: [f32; 3],
    /// Covariance (population), mm², row-major symmetric.
    pub cov_mm2: [[f32; 3]; 3],
}

/// Two passes: the mean (shifted by the first point), then the covariance around the mean.
pub fn moments<I: Iterator<Item = [f32; 3]> + Clone>(points: I) -> Result<Moments, Error> {
    let mut it = points.clone();
    let Some(first) = it.next() else {
        return Err(Error::TooFewPoints { needed: 1, got: 0 });
    };
    if !is_finite3(first) {
        return Err(Error::NonFiniteInput);
    }
    let mut count = 1u32;
    let mut s = [0.0f32; 3];
    for p in it {
        if !is_finite3(p) {
            return Err(Error::NonFiniteInput);
        }
        let d = sub(p, first);
        s = add(s, d);
        count += 1;
    }
    let mean = add(first, scale(s, 1.0 / count as f32));
    // The upper triangle, written out: nested iterator loops here cost more than the six
    // multiply-adds on the M4F at opt-level "s" (this runs over the whole cloud a dozen times
    // a frame).
    let mut c = [[0.0f32; 3]; 3];
    for p in points {
        let d = sub(p, mean);
        c[0][0] += d[0] * d[0];
        c[0][1] += d[0] * d[1];
        c[0][2] += d[0] * d[2];
        c[1][1] += d[1] * d[1];
        c[1][2] += d[1] * d[2];
        c[2][2] += d[2] * d[2];
    }
    let inv = 1.0 / count as f32;
    for i in 0..3 {
        for j in i..3 {
            c[i][j] *= inv;
            c[j][i] = c[i][j];
        }
    }
    Ok(Moments {
        count,
        mean_mm: mean,
        cov_mm2: c,
    })
}

/// Eigen-decomposition of a symmetric 3x3 matrix: eigenvalues ascending, eigenvectors as the
/// matching unit vectors. Bounded by `EIGEN_MAX_ITER` iterations.
pub fn sym_eigen3(m: [[f32; 3]; 3]) -> Result<([f32; 3], [[f32; 3]; 3]), Error> {
    let mat = Matrix3::from_fn(|i, j| m[i][j]);
    if !mat.iter().all(|v| v.is_finite()) {
        return Err(Error::NonFiniteInput);
    }
    let e = SymmetricEigen::try_new(mat, EIGEN_EPS, EIGEN_MAX_ITER)
        .ok_or(Error::NotConverged(Solver::SymmetricEigen))?;
    let mut idx = [0usize, 1, 2];
    idx.sort_unstable_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
    let mut vals = [0.0; 3];
    let mut vecs = [[0.0; 3]; 3];
    for (k, &i) in idx.iter().enumerate() {
        vals[k] = e.eigenvalues[i];
        let v: Vector3<f32> = e.eigenvectors.column(i).into_owned();
        vecs[k] = [v[0], v[1], v[2]];
    }
    if !vals.iter().all(|v| v.is_finite()) {
        return Err(Error::Degenerate(Degeneracy::SingularSystem));
    }
    Ok((vals, vecs))
}

/// Orients `n` to point from `at_mm` towards the camera origin.
#[inline]
pub fn towards_camera(n: [f32; 3], at_mm: [f32; 3]) -> [f32; 3] {
    if dot(n, at_mm) > 0.0 {
        scale(n, -1.0)
    } else {
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_round_trips() {
        let f = Frame::from_normal([1.0, 2.0, 300.0], [0.2, -0.1, -1.0], [1.0, 0.0, 0.0]).unwrap();
        let p = [5.0, -3.0, 310.0];
        let q = f.to_camera(f.to_local(p));
        assert!(norm(sub(p, q)) < 1e-3);
        assert!((dot(f.x, f.y)).abs() < 1e-6 && (norm(f.z) - 1.0).abs() < 1e-6);
        assert!(norm(sub(cross(f.x, f.y), f.z)) < 1e-6);
    }

    #[test]
    fn moments_far_from_origin_keep_precision() {
        let pts = [
            [0.0, 0.0, 400.0],
            [2.0, 0.0, 400.0],
            [0.0, 2.0, 400.0],
            [2.0, 2.0, 400.0],
        ];
        let m = moments(pts.iter().copied()).unwrap();
        assert!((m.mean_mm[0] - 1.0).abs() < 1e-6 && (m.mean_mm[2] - 400.0).abs() < 1e-6);
        assert!((m.cov_mm2[0][0] - 1.0).abs() < 1e-6 && m.cov_mm2[2][2].abs() < 1e-9);
    }

    #[test]
    fn eigen_sorted_ascending() {
        let (vals, vecs) = sym_eigen3([[3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]).unwrap();
        assert_eq!(vals, [1.0, 2.0, 3.0]);
        assert!((vecs[0][1].abs() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn normal_faces_the_camera() {
        assert_eq!(
            towards_camera([0.0, 0.0, 1.0], [0.0, 0.0, 300.0]),
            [0.0, 0.0, -1.0]
        );
        assert_eq!(
            towards_camera([0.0, 0.0, -1.0], [0.0, 0.0, 300.0]),
            [0.0, 0.0, -1.0]
        );
    }
}
