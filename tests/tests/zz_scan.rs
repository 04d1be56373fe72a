use mouthpose_kernel::fit::ellipse::{fit_direct, refine_geometric};
use mouthpose_tests::ellipse::{self as refe, Ellipse};
use mouthpose_tests::gen::{all_to_f32, all_to_f64, arc_samples, ellipse_point_normal};
use mouthpose_tests::tolerance::{self, ELLIPSE_FOOT_REL, FIT2D_RESIDUAL_MM};

fn lcg(s: &mut u64) -> f64 {
    *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*s >> 11) as f64) / ((1u64 << 53) as f64)
}

#[test]
fn scan() {
    for (ratio, sigma) in [(0.31, 0.45), (0.31, 0.2), (0.5, 0.45), (0.8, 0.45), (0.31, 0.05)] {
        let mut fails = 0;
        let mut worst: f64 = 0.0;
        let mut first = None;
        for seed in 0..300u64 {
            let mut s = seed * 7919 + 13;
            let truth = Ellipse { centre_mm: [35.0, -20.0], semi_major_mm: 9.5, semi_minor_mm: 9.5 * ratio, angle_rad: 0.0 };
            let t0 = -3.0 + 6.0 * lcg(&mut s);
            let span = std::f64::consts::PI * (1.0 + lcg(&mut s));
            let unit: Vec<(f64, f64, f64)> = (0..200).map(|_| (lcg(&mut s), lcg(&mut s), lcg(&mut s))).collect();
            let pts32 = all_to_f32(&arc_samples(|t| ellipse_point_normal(&truth, t), t0, span, sigma, &unit));
            let pts = all_to_f64(&pts32);
            let r = refe::fit_geometric(&pts).unwrap();
            let cost = refe::geometric_cost(&pts, &r);
            let slack = tolerance::fit2d_cost_slack(pts.len(), cost, FIT2D_RESIDUAL_MM.max(ELLIPSE_FOOT_REL * 9.5));
            let start = fit_direct(pts32.iter().copied()).unwrap();
            let (k, _) = refine_geometric(pts32.iter().copied(), start, 100).unwrap();
            let ke = Ellipse { centre_mm: k.centre_mm.map(f64::from), semi_major_mm: k.semi_major_mm.into(), semi_minor_mm: k.semi_minor_mm.into(), angle_rad: k.angle_rad.into() };
            let excess = (refe::geometric_cost(&pts, &ke) - cost) / slack;
            worst = worst.max(excess);
            if excess > 1.0 { fails += 1; if first.is_none() { first = Some((seed, excess, t0, span)); } }
        }
        eprintln!("SCAN ratio {} sigma {}: {} / 300 fail, worst excess/slack {:.2}, first {:?}", ratio, sigma, fails, worst, first);
    }
}
