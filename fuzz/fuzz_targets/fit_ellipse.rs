//! `fit_ellipse`: arbitrary small 2D point sets (and noisy arcs of a generating ellipse) into
//! the direct (Halir-Flusser) and paper conic fits and the bounded geometric refinement.
//!
//! Asserts:
//! - a finite, normalised ellipse (`a >= b > 0`, angle in `(-π/2, π/2]`) or a typed error:
//!   `NonFiniteInput` exactly when a point is not finite (or coordinates beyond 1e15 mm
//!   overflow), `TooFewPoints { 5, n }` below 5 points, else `Degenerate` / `NotConverged`;
//! - within the iteration caps: each algebraic fit makes at most 4 passes over the points (the
//!   centring frame's 3, the moments), the refinement at most `max_iter + 4` (frame, start, one
//!   per trial step; each with a bounded foot-point solver);
//! - distances to a fitted ellipse are finite, and `to_conic` -> `from_conic` gives it back;
//! - the refinement never ends worse than it started (`max_iter = 0` returns the start bit for
//!   bit), and a bad start is typed: non-finite -> `NonFiniteInput`, an axis <= 0 ->
//!   `Degenerate`.
#![no_main]

use core::f32::consts::FRAC_PI_2;

use libfuzzer_sys::fuzz_target;
use mouthpose_fuzz::check::within_passes;
use mouthpose_fuzz::input::{ConicInput, InitialIn};
use mouthpose_kernel::fit::ellipse::{
    fit_conic_paper, fit_direct, refine_geometric, Ellipse2, MIN_POINTS,
};
use mouthpose_kernel::{Degeneracy, Error};

fn bits(e: &Ellipse2) -> [u32; 5] {
    [
        e.centre_mm[0],
        e.centre_mm[1],
        e.semi_major_mm,
        e.semi_minor_mm,
        e.angle_rad,
    ]
    .map(f32::to_bits)
}

fn assert_ellipse(what: &str, e: &Ellipse2, pts: &[[f32; 2]]) {
    let fin = e.centre_mm.iter().all(|v| v.is_finite())
        && e.semi_major_mm.is_finite()
        && e.semi_minor_mm.is_finite()
        && e.angle_rad.is_finite();
    assert!(fin, "{what}: not finite {e:?}");
    assert!(
        e.semi_major_mm >= e.semi_minor_mm && e.semi_minor_mm > 0.0,
        "{what}: axes {e:?}"
    );
    assert!(
        e.angle_rad > -FRAC_PI_2 && e.angle_rad <= FRAC_PI_2,
        "{what}: angle {e:?}"
    );
    for p in pts.iter().take(8) {
        let d = e.signed_distance_mm(*p);
        // Finite unless the point or the ellipse is huge (a flattened one, its semi-minor
        // axis down to a subnormal, is measured as its segment:
        // `corpus/fit_ellipse/regression_distance_axis_1e-38`).
        let far = p.iter().any(|v| v.abs() > 1e15) || e.semi_major_mm > 1e15;
        assert!(
            d.is_finite() || far,
            "{what}: distance of {p:?} is {d}: {e:?}"
        );
    }
}

fn assert_typed(what: &str, e: Error, pts: &[[f32; 2]]) {
    let all_finite = pts.iter().flatten().all(|v| v.is_finite());
    let max_abs = pts.iter().flatten().fold(0.0f32, |m, v| m.max(v.abs()));
    match e {
        Error::NonFiniteInput => {
            assert!(
                !all_finite || max_abs > 1e15,
                "{what}: NonFiniteInput for finite points up to {max_abs}"
            )
        }
        _ if !all_finite => panic!("{what}: {e:?} for a non-finite point"),
        Error::TooFewPoints { needed, got } => {
            assert_eq!((needed, got as usize), (MIN_POINTS, pts.len()), "{what}")
        }
        _ if pts.len() < MIN_POINTS as usize => panic!("{what}: {e:?} for {} points", pts.len()),
        Error::Degenerate(_) | Error::NotConverged(_) => {}
        other => panic!("{what}: unexpected {other:?}"),
    }
}

fuzz_target!(|input: ConicInput| {
    let pts = input.points(false);
    let direct = within_passes("fit_direct", &pts, 4, |it| fit_direct(it));
    let paper = within_passes("fit_conic_paper", &pts, 4, |it| fit_conic_paper(it));
    for (what, r) in [("fit_direct", &direct), ("fit_conic_paper", &paper)] {
        match r {
            Ok(e) => {
                assert_ellipse(what, e, &pts);
                // The conic form gives the same ellipse back (loosely: f32 conic coefficients
                // of an ellipse far from the origin cancel).
                // Only where the coefficients keep their precision: F ~ (|c| / b)², so the
                // centre within 10 minor semi-axes of the origin, aspect at most 20.
                let reach = e.centre_mm[0].abs().max(e.centre_mm[1].abs());
                let tame = reach <= 10.0 * e.semi_minor_mm
                    && e.semi_minor_mm >= 0.05 * e.semi_major_mm
                    && (1e-2..1e3).contains(&e.semi_major_mm);
                if tame {
                    let back = Ellipse2::from_conic(e.to_conic())
                        .expect("an ellipse's conic is an ellipse");
                    let scale = e
                        .semi_major_mm
                        .max(e.centre_mm[0].abs())
                        .max(e.centre_mm[1].abs());
                    let tol = 1e-2 * scale;
                    assert!(
                        (back.semi_major_mm - e.semi_major_mm).abs() <= tol
                            && (back.semi_minor_mm - e.semi_minor_mm).abs() <= tol
                            && (back.centre_mm[0] - e.centre_mm[0]).abs() <= tol
                            && (back.centre_mm[1] - e.centre_mm[1]).abs() <= tol,
                        "{what}: conic round trip {e:?} -> {back:?}"
                    );
                }
            }
            Err(e) => assert_typed(what, *e, &pts),
        }
    }
    let start = match input.initial {
        InitialIn::FromFit => match direct.or(paper) {
            Ok(e) => e,
            Err(_) => return,
        },
        InitialIn::Given([x, y, a, b, t]) => Ellipse2 {
            centre_mm: [x, y],
            semi_major_mm: a,
            semi_minor_mm: b,
            angle_rad: t,
        },
    };
    let max_iter = u32::from(input.max_iter % 64);
    let passes = u64::from(max_iter) + 4;
    let refined = within_passes("refine_geometric", &pts, passes, |it| {
        refine_geometric(it, start, max_iter)
    });
    let start_finite = bits(&start).iter().all(|b| f32::from_bits(*b).is_finite());
    let start_positive = start.semi_major_mm > 0.0 && start.semi_minor_mm > 0.0;
    match refined {
        Ok((e, rms)) => {
            assert!(
                start_finite && start_positive,
                "bad start accepted: {start:?}"
            );
            assert!(rms.is_finite() && rms >= 0.0, "rms {rms}");
            let (e0, rms0) =
                refine_geometric(pts.iter().copied(), start, 0).expect("as above, no steps");
            assert_eq!(bits(&e0), bits(&start), "max_iter 0 changed the start");
            if bits(&e) != bits(&start) {
                assert_ellipse("refine_geometric", &e, &pts);
            }
            assert!(
                rms <= rms0,
                "refinement made it worse: rms {rms} > start {rms0}"
            );
        }
        Err(Error::NonFiniteInput) if !start_finite => {}
        Err(e) if !start_finite => panic!("non-finite start: {e:?}"),
        Err(Error::Degenerate(Degeneracy::NotAnEllipse)) if !start_positive => {}
        Err(e) if !start_positive => panic!("non-positive start {start:?}: {e:?}"),
        Err(Error::NonFiniteInput) => {}
        Err(e) => assert_typed("refine_geometric", e, &pts),
    }
});
