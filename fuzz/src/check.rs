//! Assertions the targets share.

use std::cell::Cell;

use mouthpose_kernel::estimate::{Estimate, Model};
use mouthpose_kernel::geom::Frame;
use mouthpose_kernel::state::MouthState;

/// A `Clone` iterator over a slice that counts, in a shared cell, every item any of its clones
/// hands out: the fits' passes over their input are bounded, and this measures them.
#[derive(Clone)]
pub struct Counted<'a, T> {
    items: core::slice::Iter<'a, T>,
    visits: &'a Cell<u64>,
}

impl<'a, T: Copy> Counted<'a, T> {
    /// Counts into `visits`.
    pub fn new(items: &'a [T], visits: &'a Cell<u64>) -> Self {
        Counted {
            items: items.iter(),
            visits,
        }
    }
}

impl<T: Copy> Iterator for Counted<'_, T> {
    type Item = T;
    fn next(&mut self) -> Option<T> {
        let v = self.items.next().copied()?;
        self.visits.set(self.visits.get() + 1);
        Some(v)
    }
}

/// Runs `f` over a counted view of `items` and asserts it visited at most `passes` times
/// `items.len()` points (`what` names the fit in the panic message).
pub fn within_passes<T: Copy, R>(
    what: &str,
    items: &[T],
    passes: u64,
    f: impl FnOnce(Counted<'_, T>) -> R,
) -> R {
    let visits = Cell::new(0);
    let r = f(Counted::new(items, &visits));
    let n = items.len() as u64;
    assert!(
        visits.get() <= passes * n,
        "{what}: {} point visits for {n} points, more than {passes} passes",
        visits.get()
    );
    r
}

/// All finite.
pub fn finite<const N: usize>(v: [f32; N]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Unit length within `tol`.
pub fn is_unit(v: [f32; 3], tol: f32) -> bool {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (n - 1.0).abs() <= tol
}

/// A frame with finite origin and unit axes.
pub fn assert_frame(what: &str, f: &Frame) {
    assert!(finite(f.origin_mm), "{what}: origin {f:?}");
    for axis in [f.x, f.y, f.z] {
        assert!(finite(axis) && is_unit(axis, 1e-3), "{what}: axis {f:?}");
    }
}

/// Everything in an `Ok` estimate is finite and in range, its model matches its state, and
/// its point counts only shrink from stage to stage.
pub fn assert_estimate(e: &Estimate, pushed: u32) {
    let p = &e.pose;
    assert!(finite(p.centre_mm), "pose centre {e:?}");
    assert!(
        is_unit(p.normal, 1e-3) && is_unit(p.x_axis, 1e-3),
        "pose axes {e:?}"
    );
    let d = p.normal[0] * p.x_axis[0] + p.normal[1] * p.x_axis[1] + p.normal[2] * p.x_axis[2];
    assert!(d.abs() < 1e-3, "pose axes not orthogonal {e:?}");
    let r = p.rotation();
    assert!(r.iter().all(|row| finite(*row)), "rotation {e:?}");
    assert!(finite(p.euler_zyx_rad()), "euler {e:?}");
    // Closed is a quadric, half-open an ellipse, open a circle, in every mode and state policy
    // (auto mode once broke this: `corpus/pipeline/regression_auto_half_open_with_circle`).
    let conic_matches = |circle: bool| circle == (e.state == MouthState::Open);
    match (&e.model, e.state) {
        (Model::Quadric(q), MouthState::Closed) => {
            assert_frame("quadric frame", &q.frame);
            assert!(finite(q.coeffs), "quadric {e:?}");
        }
        (Model::Ellipse(c), MouthState::HalfOpen | MouthState::Open)
        | (Model::Circle(c), MouthState::HalfOpen | MouthState::Open) => {
            let circle = matches!(e.model, Model::Circle(_));
            assert!(
                conic_matches(circle),
                "model does not match the state: {e:?}"
            );
            assert_frame("conic frame", &c.frame);
            assert!(
                c.semi_major_mm.is_finite()
                    && c.semi_minor_mm.is_finite()
                    && c.semi_major_mm > 0.0
                    && c.semi_minor_mm > 0.0,
                "conic axes {e:?}"
            );
            assert!(finite(c.point_at(1.0)), "conic point {e:?}");
        }
        _ => panic!("model does not match the state: {e:?}"),
    }
    let f = &e.fit;
    assert!(
        f.rmse_mm.is_finite() && f.rmse_mm >= 0.0 && f.mae_mm.is_finite() && f.mae_mm >= 0.0,
        "fit metrics {e:?}"
    );
    assert!(f.r2.is_finite() && f.r2 <= 1.0 + 1e-5, "fit R² {e:?}");
    let q = &e.quality;
    assert!((0.0..=1.0).contains(&q.score), "quality score {e:?}");
    assert!((0.0..=1.0).contains(&q.arc_coverage), "arc coverage {e:?}");
    let ev = &e.evidence;
    assert!(
        finite([
            ev.opening_width_mm,
            ev.opening_height_mm,
            ev.aspect,
            ev.cavity_fraction
        ]),
        "evidence {e:?}"
    );
    let c = &e.points;
    assert_eq!(c.input, pushed, "input count {e:?}");
    assert!(
        c.valid <= c.input && c.voxels <= c.valid && c.surface <= c.voxels,
        "point counts {e:?}"
    );
}
