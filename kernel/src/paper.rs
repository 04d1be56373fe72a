//! The `paper` mode: FP-MODs as published, for reproduction and comparison.
//!
//! - Closed (Algorithm S1): least-squares quadric `z = f(x, y)` over all points in the camera
//!   frame, with RMSE / MAE / R². The paper computes no posture for a closed mouth; as an
//!   extension the surface normal at the cloud's centroid is reported.
//! - Half-open (Algorithm S2, Eqs. 2-10): plane `z = a x + b y + c` by the normal equations;
//!   every point projected onto it; unconstrained conic fit `min ||M q||` to the projected
//!   `(x, y)` of all points; ellipse centre, semi-axes and angle; the ellipse sampled on the
//!   plane and the normal taken as `(P2 - P1) × (P3 - P1)` from three samples.
//!   (The rotation by `Rz(theta)` and the refit in the paper only re-express the same ellipse;
//!   the samples lie on the fitted plane.)
//! - Open (Algorithm S3): the same with an algebraic (Kasa) circle, `|r|` taken.
//!
//! One deliberate deviation: the three-point normal's sign is arbitrary in the paper; here it
//! is oriented towards the camera, as the posture must be.

use crate::error::{Degeneracy, Error};
use crate::estimate::{Estimate, Mode, Model, PointCounts, Quality, QualityFlags, SpatialConic};
use crate::fit::{circle, ellipse, plane, quadric};
use crate::geom::{self, Frame};
use crate::pose::{angle_between_rad, three_point_normal, Pose};
use crate::state::{MouthState, StateEvidence, StatePolicy, StateSource};
use crate::voxel::Voxel;

/// Fewest down-sampled points for a paper-mode estimate to be trusted (the robust mode's
/// threshold for lip-surface points).
const MIN_TRUSTED_POINTS: usize = 60;

/// The paper has no quality figure; this is an extension that says when its answer cannot be
/// trusted whatever the algorithm: too few points ([`QualityFlags::FEW_POINTS`]), or a cloud
/// whose total-least-squares plane is seen at a grazing angle ([`QualityFlags::OBLIQUE`]; the
/// paper's `z` regression understates that tilt, so its own normal cannot tell). The pipeline
/// lowers the score of an oblique estimate.
fn paper_quality(cells: &[Voxel]) -> Quality {
    let mut q = Quality {
        score: 1.0,
        arc_coverage: 1.0,
        flags: QualityFlags(0),
    };
    if cells.len() < MIN_TRUSTED_POINTS {
        q.flags.0 |= QualityFlags::FEW_POINTS;
        q.score *= Quality::DISTRUST_FACTOR;
    }
    if let Ok(fit) = plane::fit_tls(cells.iter().map(|c| c.centroid_mm())) {
        let p = fit.plane;
        let sight = [-p.point_mm[0], -p.point_mm[1], -p.point_mm[2]];
        if angle_between_rad(p.normal, sight) > Quality::OBLIQUE_MIN_RAD {
            q.flags.0 |= QualityFlags::OBLIQUE;
        }
    }
    q
}

/// Paper-mode estimate of one down-sampled cloud. With [`StatePolicy::Auto`] the state comes
/// from the robust mode's geometric classifier (the paper takes it from the segmenter).
pub(crate) fn estimate(
    cells: &[Voxel],
    policy: StatePolicy,
    counts: PointCounts,
) -> Result<Estimate, Error> {
    let (state, source, evidence) = match policy {
        StatePolicy::Given(s) => (s, StateSource::Given, StateEvidence::default()),
        StatePolicy::Auto => {
            let (s, evidence) = auto_state(cells, counts)?;
            (s, StateSource::Auto, evidence)
        }
    };
    estimate_in_state(cells, (state, source, evidence), counts)
}

/// The robust mode's state and its evidence (an opening's conic no wider than a mouth, as
/// the robust mode's own estimate takes it). Never inlined, nor is [`estimate_in_state`]:
/// their frames come one after the other, not one under the other.
#[inline(never)]
fn auto_state(cells: &[Voxel], counts: PointCounts) -> Result<(MouthState, StateEvidence), Error> {
    let max_semi_mm = crate::robust::OPENING_MAX_SEMI_MM;
    let r = crate::robust::estimate(cells, StatePolicy::Auto, counts, false, max_semi_mm, None)?;
    Ok((r.state, r.evidence))
}

/// The paper's fit for a known state.
#[inline(never)]
fn estimate_in_state(
    cells: &[Voxel],
    (state, source, evidence): (MouthState, StateSource, StateEvidence),
    counts: PointCounts,
) -> Result<Estimate, Error> {
    let pts = || cells.iter().map(|c| c.centroid_mm());
    let n = cells.len() as u32;
    let quality = paper_quality(cells);
    if state == MouthState::Closed {
        let m = geom::moments(pts())?;
        let frame = Frame {
            origin_mm: m.mean_mm,
            x: [1.0, 0.0, 0.0],
            y: [0.0, 1.0, 0.0],
            z: [0.0, 0.0, 1.0],
        };
        let (surface, metrics) = quadric::fit_surface(pts(), &frame)?;
        let mut quality = quality;
        // `frame.z` points away from the camera: lips (convex towards it) have a positive
        // Hessian, a bowl opening towards the camera a negative one.
        if surface.hessian_eigenvalues()[1] < -Quality::CONCAVE_MIN_CURVATURE_PER_MM {
            quality.flags.0 |= QualityFlags::CONCAVE;
            quality.score *= Quality::DISTRUST_FACTOR;
        }
        let centre = surface.point_at(0.0, 0.0);
        let normal = surface
            .normal_at(0.0, 0.0)
            .ok_or(Error::Degenerate(Degeneracy::SingularSystem))?;
        let pose = Pose::new(centre, normal, [1.0, 0.0, 0.0])
            .ok_or(Error::Degenerate(Degeneracy::SingularSystem))?;
        return Ok(Estimate {
            state,
            state_source: source,
            evidence,
            mode: Mode::Paper,
            pose,
            model: Model::Quadric(surface),
            fit: metrics,
            points: PointCounts {
                surface: n,
                inliers: n,
                ..counts
            },
            quality,
        });
    }
    let (_, abc) = plane::fit_z_regression(pts())?;
    let z_on_plane = |x: f32, y: f32| abc[0] * x + abc[1] * y + abc[2];
    let xy = || pts().map(|p| [p[0], p[1]]);
    let (centre2, a_mm, b_mm, angle) = if state == MouthState::Open {
        let c = circle::fit_kasa(xy())?;
        (c.centre_mm, c.radius_mm, c.radius_mm, 0.0)
    } else {
        let e = ellipse::fit_conic_paper(xy())?;
        (e.centre_mm, e.semi_major_mm, e.semi_minor_mm, e.angle_rad)
    };
    let sample = |t: f32| {
        let (st, ct) = crate::math::sin_cos(t);
        let (sa, ca) = crate::math::sin_cos(angle);
        let x = centre2[0] + a_mm * ct * ca - b_mm * st * sa;
        let y = centre2[1] + a_mm * ct * sa + b_mm * st * ca;
        [x, y, z_on_plane(x, y)]
    };
    let tau = core::f32::consts::TAU;
    let normal = three_point_normal(sample(0.0), sample(tau / 3.0), sample(2.0 * tau / 3.0))
        .ok_or(Error::Degenerate(Degeneracy::Collinear))?;
    let centre = [centre2[0], centre2[1], z_on_plane(centre2[0], centre2[1])];
    // Outward at the centre (the three-point normal is oriented at its first sample).
    let normal = geom::towards_camera(normal, centre);
    let major = geom::sub(sample(0.0), centre);
    let pose = Pose::new(centre, normal, major).ok_or(Error::Degenerate(Degeneracy::Collinear))?;
    let conic = SpatialConic {
        frame: pose.frame(),
        semi_major_mm: a_mm,
        semi_minor_mm: b_mm,
    };
    // The paper's figures: distances of the projected points to the fitted curve.
    let in_plane = ellipse::Ellipse2 {
        centre_mm: [0.0, 0.0],
        semi_major_mm: a_mm,
        semi_minor_mm: b_mm,
        angle_rad: 0.0,
    }
    .prepared();
    let metrics = quadric::metrics(pts(), |p| {
        let l = conic.frame.to_local(p);
        let d = if state == MouthState::Open {
            crate::math::sqrt(l[0] * l[0] + l[1] * l[1]) - a_mm
        } else {
            in_plane.distance_mm([l[0], l[1]])
        };
        (d, 0.0)
    });
    Ok(Estimate {
        state,
        state_source: source,
        evidence,
        mode: Mode::Paper,
        pose,
        model: if state == MouthState::Open {
            Model::Circle(conic)
        } else {
            Model::Ellipse(conic)
        },
        fit: metrics,
        points: PointCounts {
            surface: n,
            inliers: n,
            ..counts
        },
        quality,
    })
}
