//! `fit_circle`: arbitrary small 2D point sets (and noisy arcs of a generating circle) into
//! the Kasa and Hyper fits and the bounded geometric refinement.
//!
//! Asserts:
//! - a finite circle with a positive radius, or a typed error: `NonFiniteInput` exactly when a
//!   point is not finite (or coordinates beyond 1e15 mm overflow), `TooFewPoints { 3, n }`
//!   below 3 points, else `Degenerate` / `NotConverged`;
//! - within the iteration caps: each algebraic fit makes at most 4 passes over the points (the
//!   centring frame's 3, the moments), the refinement at most `max_iter + 4` (frame, start, one
//!   per trial step);
//! - the refinement never ends worse than it started (its RMS residual is at most the start's,
//!   which it reports for `max_iter = 0` while returning the start bit for bit), and a bad
//!   start is typed: non-finite -> `NonFiniteInput`, radius <= 0 -> `Degenerate`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mouthpose_fuzz::check::within_passes;
use mouthpose_fuzz::input::{ConicInput, InitialIn};
use mouthpose_kernel::fit::circle::{fit_hyper, fit_kasa, refine_geometric, Circle2, MIN_POINTS};
use mouthpose_kernel::{Degeneracy, Error};

fn assert_circle(what: &str, c: &Circle2) {
    assert!(
        c.centre_mm.iter().all(|v| v.is_finite()) && c.radius_mm.is_finite() && c.radius_mm > 0.0,
        "{what}: {c:?}"
    );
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
    let pts = input.points(true);
    let kasa = within_passes("fit_kasa", &pts, 4, |it| fit_kasa(it));
    let hyper = within_passes("fit_hyper", &pts, 4, |it| fit_hyper(it));
    for (what, r) in [("fit_kasa", &kasa), ("fit_hyper", &hyper)] {
        match r {
            Ok(c) => assert_circle(what, c),
            Err(e) => assert_typed(what, *e, &pts),
        }
    }
    let start = match input.initial {
        InitialIn::FromFit => match hyper.or(kasa) {
            Ok(c) => c,
            Err(_) => return,
        },
        InitialIn::Given([x, y, r, _, _]) => Circle2 {
            centre_mm: [x, y],
            radius_mm: r,
        },
    };
    let max_iter = u32::from(input.max_iter % 64);
    let passes = u64::from(max_iter) + 4;
    let refined = within_passes("refine_geometric", &pts, passes, |it| {
        refine_geometric(it, start, max_iter)
    });
    let start_finite = start.centre_mm.iter().all(|v| v.is_finite()) && start.radius_mm.is_finite();
    let start_positive = start.radius_mm > 0.0;
    match refined {
        Ok((c, rms)) => {
            assert!(
                start_finite && start.radius_mm > 0.0,
                "bad start accepted: {start:?}"
            );
            assert_circle("refine_geometric", &c);
            assert!(rms.is_finite() && rms >= 0.0, "rms {rms}");
            let (c0, rms0) =
                refine_geometric(pts.iter().copied(), start, 0).expect("as above, no steps");
            assert_eq!(
                (c0.centre_mm.map(f32::to_bits), c0.radius_mm.to_bits()),
                (start.centre_mm.map(f32::to_bits), start.radius_mm.to_bits()),
                "max_iter 0 changed the start"
            );
            assert!(
                rms <= rms0,
                "refinement made it worse: rms {rms} > start {rms0}"
            );
        }
        Err(Error::NonFiniteInput) if !start_finite => {}
        Err(e) if !start_finite => panic!("non-finite start: {e:?}"),
        Err(Error::Degenerate(Degeneracy::NotAnEllipse)) if !start_positive => {}
        Err(e) if !start_positive => panic!("radius {}: {e:?}", start.radius_mm),
        Err(Error::NonFiniteInput) => {}
        Err(e) => assert_typed("refine_geometric", e, &pts),
    }
});
