//! One group's summary, and the failure convention (module docs of [`super`]): failures are
//! left out of the means and ranked worst (`+inf`) in the angle median and p95; one more mean
//! counts them as 180 deg, the rule of issue #2's targets.

use super::jobs::Run;

/// Summary of one group of runs (one configuration, a set of scenes).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Summary {
    /// Runs (scenes).
    pub n: usize,
    /// Failed runs (typed kernel errors).
    pub failures: usize,
    /// Mean angle error over the successes, deg.
    pub angle_mean_deg: f64,
    /// Mean angle error over every run with each failure counted as 180 deg (issue #2's rule
    /// for its targets), deg.
    pub angle_mean_fail180_deg: f64,
    /// Median angle error, failures as `+inf`, deg.
    pub angle_median_deg: f64,
    /// 95th percentile of the angle error, failures as `+inf`, deg.
    pub angle_p95_deg: f64,
    /// Mean Euler ZYX deviation (paper Eqs. 17-18) over the successes, deg.
    pub euler_mean_deg: f64,
    /// Mean centre error over the successes, mm.
    pub centre_mean_mm: f64,
    /// Median centre error over the successes, mm.
    pub centre_median_mm: f64,
    /// Fraction of the successes with the true state.
    pub state_ok: f64,
    /// Fraction of the successes flagged low quality.
    pub low_quality: f64,
    /// Successes whose model is a quadric surface (closed mouths), over which the next three
    /// are taken.
    pub quadric_n: usize,
    /// Mean quadric RMSE (paper Eq. 12), mm.
    pub quadric_rmse_mm: f64,
    /// Mean quadric MAE (Eq. 13), mm.
    pub quadric_mae_mm: f64,
    /// Mean quadric R² (Eqs. 14-15).
    pub quadric_r2: f64,
    /// Mean kernel time per frame over every run, failures included, ms.
    pub time_mean_ms: f64,
    /// Median kernel time per frame, ms.
    pub time_median_ms: f64,
    /// Mean thread CPU time per frame over every run, ms (NaN without a thread CPU clock).
    pub cpu_mean_ms: f64,
    /// Median thread CPU time per frame, ms.
    pub cpu_median_ms: f64,
}

/// The angle error a failure counts as in [`Summary::angle_mean_fail180_deg`], deg.
pub const FAILURE_DEG: f64 = 180.0;

/// Quantile `q` (0..=1) of ascending `sorted` by linear interpolation between order
/// statistics (`numpy.quantile`'s default); `+inf` entries (failures) sort last and make any
/// quantile that reaches them `+inf`. NaN when empty.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    let frac = pos - lo as f64;
    let (a, b) = (sorted[lo], sorted[hi]);
    if frac == 0.0 || a == b {
        a
    } else if b.is_infinite() {
        f64::INFINITY
    } else {
        a + (b - a) * frac
    }
}

/// Arithmetic mean; NaN when empty.
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn fraction(k: usize, n: usize) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        k as f64 / n as f64
    }
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// Summarises `group`. Sums run in the group's order, so equal groups give bit-identical
/// summaries.
pub fn summarise<'a>(group: impl Iterator<Item = &'a Run>) -> Summary {
    let (mut angles, mut euler, mut centres, mut times) = (vec![], vec![], vec![], vec![]);
    let mut cpu = vec![];
    let (mut rmse, mut mae, mut r2) = (vec![], vec![], vec![]);
    let (mut n, mut failures, mut state_ok, mut low) = (0, 0, 0, 0);
    for run in group {
        n += 1;
        times.push(run.timing.total / 1000.0);
        cpu.extend(run.cpu_us.map(|us| us / 1000.0));
        match &run.result {
            Ok(f) => {
                angles.push(f64::from(f.errors.angle_deg));
                euler.push(f64::from(f.errors.euler_dev_deg));
                centres.push(f64::from(f.errors.centre_mm));
                state_ok += usize::from(f.errors.state_ok);
                low += usize::from(f.low_quality);
                if let Some(q) = f.quadric {
                    rmse.push(f64::from(q.rmse_mm));
                    mae.push(f64::from(q.mae_mm));
                    r2.push(f64::from(q.r2));
                }
            }
            Err(_) => failures += 1,
        }
    }
    let ok = n - failures;
    let angle_mean_deg = mean(&angles);
    let angle_mean_fail180_deg = if n == 0 {
        f64::NAN
    } else {
        (angles.iter().sum::<f64>() + FAILURE_DEG * failures as f64) / n as f64
    };
    let ranked = sorted(
        angles
            .into_iter()
            .chain(std::iter::repeat_n(f64::INFINITY, failures))
            .collect(),
    );
    let centres_sorted = sorted(centres.clone());
    let times_sorted = sorted(times.clone());
    let cpu_sorted = sorted(cpu.clone());
    Summary {
        n,
        failures,
        angle_mean_deg,
        angle_mean_fail180_deg,
        angle_median_deg: quantile(&ranked, 0.5),
        angle_p95_deg: quantile(&ranked, 0.95),
        euler_mean_deg: mean(&euler),
        centre_mean_mm: mean(&centres),
        centre_median_mm: quantile(&centres_sorted, 0.5),
        state_ok: fraction(state_ok, ok),
        low_quality: fraction(low, ok),
        quadric_n: rmse.len(),
        quadric_rmse_mm: mean(&rmse),
        quadric_mae_mm: mean(&mae),
        quadric_r2: mean(&r2),
        time_mean_ms: mean(&times),
        time_median_ms: quantile(&times_sorted, 0.5),
        cpu_mean_ms: mean(&cpu),
        cpu_median_ms: quantile(&cpu_sorted, 0.5),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::commands::eval::jobs::{Failed, Fitted};
    use crate::run::Timing;
    use crate::truth::Errors;
    use mouthpose_kernel::MouthState;

    fn ok(angle_deg: f32, time_us: f64) -> Run {
        Run {
            result: Ok(Fitted {
                errors: Errors {
                    angle_deg,
                    euler_dev_deg: 2.0 * angle_deg,
                    centre_mm: 1.0,
                    state_ok: true,
                },
                state: MouthState::Open,
                quality_score: 1.0,
                low_quality: false,
                quadric: None,
            }),
            timing: Timing {
                voxel_us: 0.0,
                fit_us: time_us,
                total: time_us,
            },
            cpu_us: Some(time_us / 2.0),
        }
    }

    fn failed() -> Run {
        Run {
            result: Err(Failed {
                kind: "degenerate",
                message: "no contour".into(),
            }),
            timing: Timing::default(),
            cpu_us: None,
        }
    }

    #[test]
    fn quantiles_interpolate_and_rank_failures_last() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&v, 0.5), 2.5);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert!((quantile(&v, 0.95) - 3.85).abs() < 1e-12);
        let f = [1.0, 2.0, 3.0, f64::INFINITY];
        assert_eq!(quantile(&f, 0.5), 2.5);
        assert_eq!(quantile(&f, 0.95), f64::INFINITY);
        assert!(quantile(&[], 0.5).is_nan());
        // Exactly on an order statistic next to a failure: no inf * 0 = NaN.
        let g = [1.0, 2.0, f64::INFINITY];
        assert_eq!(quantile(&g, 0.5), 2.0);
    }

    #[test]
    fn failures_are_out_of_the_means_and_worst_in_the_ranks() {
        let runs = [ok(1.0, 1000.0), ok(3.0, 3000.0), failed(), failed()];
        let s = summarise(runs.iter());
        assert_eq!((s.n, s.failures), (4, 2));
        assert_eq!(s.angle_mean_deg, 2.0);
        assert_eq!(s.angle_mean_fail180_deg, (1.0 + 3.0 + 360.0) / 4.0);
        assert_eq!(s.euler_mean_deg, 4.0);
        // Ranked: 1, 3, inf, inf: the median lies between 3 and a failure.
        assert_eq!(s.angle_median_deg, f64::INFINITY);
        assert_eq!(s.angle_p95_deg, f64::INFINITY);
        // Time over every run, failures (0 us here) included.
        assert_eq!(s.time_mean_ms, 1.0);
        // CPU time where measured (not on the failures here).
        assert_eq!(s.cpu_mean_ms, 1.0);
        assert_eq!(s.state_ok, 1.0);
        assert_eq!(s.quadric_n, 0);
        assert!(s.quadric_rmse_mm.is_nan());
    }

    #[test]
    fn an_empty_group_has_no_numbers() {
        let s = summarise(std::iter::empty());
        assert_eq!((s.n, s.failures), (0, 0));
        assert!(s.angle_mean_deg.is_nan() && s.angle_median_deg.is_nan());
        assert!(s.angle_mean_fail180_deg.is_nan());
    }
}
