//! `eval`'s accuracy plots: the angle error against the head tilt, and the empirical CDF of the
//! angle errors.
//!
//! A failure (no estimate) is passed as a non-finite error (`f64::INFINITY`) and is shown as
//! one, never dropped: in [`error_vs_tilt`] as a cross in a "failed" band above the largest
//! error, in [`error_cdf`] as a CDF that stops below 1 (it counts in `n`). Both legends give
//! each series' count, median and failures.

use std::path::Path;

use plotters::prelude::*;

use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::canvas::{plot_err, render, series_colour, Area, FAMILY};

/// One series of (x, y) points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// For [`error_vs_tilt`]: (head tilt deg, angle error deg); a failure has a non-finite
    /// error.
    pub points: Vec<(f64, f64)>,
}

/// Size of both plots, px.
pub const SIZE_PX: (u32, u32) = (1150, 640);
/// Width of the legend column right of the plot, px.
pub const LEGEND_PX: u32 = 390;
/// Series up to which each CDF line is labelled where it stops.
const MAX_END_LABELS: usize = 3;
/// Width of a tilt bin for the median line, deg.
pub const TILT_BIN_DEG: f64 = 5.0;
/// The band above the error axis where failures are drawn (a pale sand, unlike any grey of
/// the grid or the text).
pub const FAILED_BAND: RGBColor = RGBColor(240, 232, 205);
/// Points a tilt bin needs before its median is drawn.
pub const MIN_PER_BIN: usize = 3;

/// A round axis end at or above `v`: a multiple of a 1-2-2.5-5 step, about six steps to `v`.
fn axis_max(v: f64, at_least: f64) -> f64 {
    let v = if v.is_finite() {
        v.max(at_least)
    } else {
        at_least
    };
    let step = super::canvas::nice_ceil(v / 6.0);
    (v / step - 1e-9).ceil() * step
}

/// Quantile `q` (0..=1) of `sorted` (ascending, failures as +inf last), interpolated like the
/// eval tables' (`commands::eval::stats::quantile`), so legends and tables agree; `None` when
/// empty.
fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    (!sorted.is_empty()).then(|| crate::commands::eval::stats::quantile(sorted, q))
}

/// Ascending copy with every non-finite value (a failure) as +inf at the end.
fn sorted_errors(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values
        .map(|e| if e.is_finite() { e } else { f64::INFINITY })
        .collect();
    v.sort_by(f64::total_cmp);
    v
}

fn deg(v: Option<f64>) -> String {
    match v {
        None => "-".into(),
        Some(x) if x.is_finite() => format!("{x:.1}°"),
        Some(_) => "failed".into(),
    }
}

/// Binned medians of one series: (bin centre deg, median error deg or +inf), bins of
/// [`TILT_BIN_DEG`] from `x0_deg` with at least [`MIN_PER_BIN`] points.
pub fn binned_medians(points: &[(f64, f64)], x0_deg: f64) -> Vec<(f64, f64)> {
    let mut bins: std::collections::BTreeMap<i64, Vec<f64>> = Default::default();
    for &(x, y) in points.iter().filter(|(x, _)| x.is_finite()) {
        let k = ((x - x0_deg) / TILT_BIN_DEG).floor() as i64;
        bins.entry(k).or_default().push(y);
    }
    bins.into_iter()
        .filter(|(_, ys)| ys.len() >= MIN_PER_BIN)
        .map(|(k, ys)| {
            let s = sorted_errors(ys.into_iter());
            let m = quantile(&s, 0.5).unwrap_or(f64::NAN);
            (x0_deg + (k as f64 + 0.5) * TILT_BIN_DEG, m)
        })
        .collect()
}

/// How a legend entry's swatch looks.
#[derive(Debug, Clone, Copy)]
enum Swatch {
    Dot,
    Line,
}

/// One legend entry: swatch, colour, the series' label and its numbers (second line).
struct Entry {
    swatch: Swatch,
    colour: RGBColor,
    label: String,
    detail: String,
}

/// The legend column right of the plot: one entry per series, label over its numbers.
fn draw_legend(area: &Area<'_>, entries: &[Entry]) -> anyhow::Result<()> {
    let mut y = 60;
    for e in entries {
        match e.swatch {
            Swatch::Dot => area.draw(&Circle::new((16, y + 9), 6, e.colour.filled())),
            Swatch::Line => area.draw(&PathElement::new(
                vec![(4, y + 9), (28, y + 9)],
                e.colour.stroke_width(4),
            )),
        }
        .map_err(plot_err)?;
        area.draw(&Text::new(
            e.label.clone(),
            (38, y),
            FontDesc::new(FAMILY, 16.0, FontStyle::Bold),
        ))
        .map_err(plot_err)?;
        if !e.detail.is_empty() {
            area.draw(&Text::new(
                e.detail.clone(),
                (38, y + 21),
                (FAMILY, 14).into_font().color(&RGBColor(60, 60, 60)),
            ))
            .map_err(plot_err)?;
        }
        y += 52;
    }
    Ok(())
}

/// An axis label in degrees: `5`, `12.5` (never `5.0`, never `-0`).
fn deg_label(v: f64) -> String {
    let v = v + 0.0;
    if (v - v.round()).abs() < 1e-6 {
        format!("{:.0}", v.round() + 0.0)
    } else {
        format!("{v:.1}")
    }
}

/// The title over the whole figure; the plot (left) and legend (right) areas under it.
fn layout<'b>(root: &Area<'b>, title: &str) -> anyhow::Result<(Area<'b>, Area<'b>)> {
    let body = root
        .titled(title, (FAMILY, 22).into_font())
        .map_err(plot_err)?;
    Ok(body.split_horizontally(SIZE_PX.0 - LEGEND_PX))
}

/// Count, median and failures of one series, for its legend entry.
fn detail(sorted: &[f64]) -> String {
    let n = sorted.len();
    if n == 0 {
        return "no data".into();
    }
    let failed = sorted.iter().filter(|e| !e.is_finite()).count();
    format!(
        "n {n}, median {}, p90 {}, {failed} failed",
        deg(quantile(sorted, 0.5)),
        deg(quantile(sorted, 0.9))
    )
}

/// Angle error (deg) against head tilt (deg): one scatter per series and, per series, a thick
/// line through the median of each [`TILT_BIN_DEG`] tilt bin. Failures are crosses in a
/// [`FAILED_BAND`] above the largest error. Writes a PNG to `path`.
pub fn error_vs_tilt(path: &Path, title: &str, series: &[Series]) -> anyhow::Result<()> {
    let all = || series.iter().flat_map(|s| s.points.iter().copied());
    let finite_x = || all().map(|p| p.0).filter(|x| x.is_finite());
    let x_lo = finite_x().fold(0.0f64, f64::min);
    let x_lo = if x_lo < 0.0 {
        -axis_max(-x_lo, 5.0)
    } else {
        0.0
    };
    let x_hi = axis_max(finite_x().fold(0.0f64, f64::max), 5.0);
    let y_max = axis_max(
        all()
            .map(|p| p.1)
            .filter(|y| y.is_finite())
            .fold(0.0, f64::max)
            * 1.03,
        5.0,
    );
    let any_failed = all().any(|p| !p.1.is_finite());
    let no_tilt = all().filter(|p| !p.0.is_finite()).count();
    // The failure band sits above the error axis.
    let (y_top, y_fail) = if any_failed {
        (y_max * 1.12, y_max * 1.06)
    } else {
        (y_max, y_max)
    };
    let y_of = |y: f64| if y.is_finite() { y } else { y_fail };

    render(path, SIZE_PX, |root| {
        let (plot, legend) = layout(root, title)?;
        let mut chart = ChartBuilder::on(&plot)
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(x_lo..x_hi, 0.0..y_top)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("head tilt: true normal vs line of sight (deg)")
            .y_desc("angle error of the normal (deg)")
            .x_label_formatter(&|x| deg_label(*x))
            .y_label_formatter(&|y| {
                if *y > y_max + 1e-9 {
                    String::new()
                } else {
                    deg_label(*y)
                }
            })
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 16))
            .light_line_style(RGBColor(246, 246, 246))
            .bold_line_style(RGBColor(220, 220, 220))
            .draw()
            .map_err(plot_err)?;
        if any_failed {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x_lo, y_max), (x_hi, y_top)],
                    FAILED_BAND.filled(),
                )))
                .map_err(plot_err)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    "failed (no estimate)",
                    (x_lo + 0.01 * (x_hi - x_lo), y_top - 0.005 * y_top),
                    (FAMILY, 14).into_font().color(&RGBColor(90, 80, 50)),
                )))
                .map_err(plot_err)?;
        }
        let mut entries = Vec::new();
        for (i, s) in series.iter().enumerate() {
            let c = series_colour(i);
            let sorted = sorted_errors(s.points.iter().map(|p| p.1));
            let ok = s
                .points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite());
            chart
                .draw_series(ok.map(|&(x, y)| Circle::new((x, y), 3, c.mix(0.55).filled())))
                .map_err(plot_err)?;
            let failed = s
                .points
                .iter()
                .filter(|p| p.0.is_finite() && !p.1.is_finite());
            chart
                .draw_series(failed.map(|&(x, _)| Cross::new((x, y_fail), 5, c.stroke_width(2))))
                .map_err(plot_err)?;
            let medians: Vec<(f64, f64)> = binned_medians(&s.points, x_lo)
                .into_iter()
                .map(|(x, m)| (x, y_of(m)))
                .collect();
            chart
                .draw_series(LineSeries::new(medians.iter().copied(), c.stroke_width(3)))
                .map_err(plot_err)?;
            chart
                .draw_series(
                    medians
                        .iter()
                        .map(|&p| Circle::new(p, 5, ShapeStyle::from(c).filled())),
                )
                .map_err(plot_err)?;
            entries.push(Entry {
                swatch: Swatch::Dot,
                colour: c,
                label: s.label.clone(),
                detail: detail(&sorted),
            });
        }
        entries.push(Entry {
            swatch: Swatch::Line,
            colour: RGBColor(40, 40, 40),
            label: "binned median".into(),
            detail: format!("per {TILT_BIN_DEG}° of tilt, bins of ≥ {MIN_PER_BIN} scenes"),
        });
        if any_failed {
            entries.push(Entry {
                swatch: Swatch::Line,
                colour: FAILED_BAND,
                label: "failed".into(),
                detail: "crosses: no estimate".into(),
            });
        }
        if no_tilt > 0 {
            entries.push(Entry {
                swatch: Swatch::Dot,
                colour: RGBColor(160, 160, 160),
                label: format!("{no_tilt} without a tilt"),
                detail: "not drawn".into(),
            });
        }
        draw_legend(&legend, &entries)
    })
}

/// The step points of one series' empirical CDF up to `x_max_deg`: it rises by `1/n` at each
/// finite error and ends at the right edge at the fraction of errors `<= x_max_deg`, so that
/// failures (non-finite) and errors beyond the axis keep it below 1.
pub fn cdf_steps(sorted: &[f64], x_max_deg: f64) -> Vec<(f64, f64)> {
    let n = sorted.len() as f64;
    let mut out = vec![(0.0, 0.0)];
    let mut k = 0usize;
    for &e in sorted.iter().filter(|e| **e <= x_max_deg) {
        let e = e.max(0.0);
        out.push((e, k as f64 / n));
        k += 1;
        out.push((e, k as f64 / n));
    }
    out.push((x_max_deg, k as f64 / n));
    out
}

/// The empirical CDF of angle errors (deg), one line per series (label, errors; a failure is
/// `f64::INFINITY` and counts in `n`, so the line stops below 1, labelled with its failures).
/// Writes a PNG to `path`.
pub fn error_cdf(path: &Path, title: &str, series: &[(String, Vec<f64>)]) -> anyhow::Result<()> {
    let sorted: Vec<Vec<f64>> = series
        .iter()
        .map(|(_, v)| sorted_errors(v.iter().copied()))
        .collect();
    let finite = sorted_errors(
        sorted
            .iter()
            .flat_map(|s| s.iter().copied())
            .filter(|e| e.is_finite()),
    );
    // The axis ends at the largest error, unless a few outliers would squash the rest: then at
    // 1.5 times the 95th percentile (the legend counts what lies beyond).
    let largest = finite.last().copied().unwrap_or(0.0);
    let p95 = quantile(&finite, 0.95).unwrap_or(0.0);
    let x_max = axis_max(largest * 1.02, 5.0).min(axis_max(1.5 * p95, 5.0));
    render(path, SIZE_PX, |root| {
        let (plot, legend) = layout(root, title)?;
        let mut chart = ChartBuilder::on(&plot)
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..x_max, 0.0..1.04)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("angle error of the normal (deg)")
            .y_desc("fraction of scenes with a smaller error")
            .y_labels(11)
            .x_label_formatter(&|x| deg_label(*x))
            .y_label_formatter(&|y| format!("{y:.1}"))
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 16))
            .light_line_style(RGBColor(246, 246, 246))
            .bold_line_style(RGBColor(220, 220, 220))
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(LineSeries::new(
                [(0.0, 1.0), (x_max, 1.0)],
                RGBColor(150, 150, 150).stroke_width(1),
            ))
            .map_err(plot_err)?;
        let mut entries = Vec::new();
        for (i, ((label, _), s)) in series.iter().zip(&sorted).enumerate() {
            let c = series_colour(i);
            let beyond = s.iter().filter(|e| e.is_finite() && **e > x_max).count();
            let failed = s.iter().filter(|e| !e.is_finite()).count();
            let mut text = detail(s);
            if beyond > 0 {
                text.push_str(&format!(", {beyond} > {}°", deg_label(x_max)));
            }
            if !s.is_empty() {
                let steps = cdf_steps(s, x_max);
                let end = steps.last().map_or(0.0, |p| p.1);
                chart
                    .draw_series(LineSeries::new(steps, c.stroke_width(3)))
                    .map_err(plot_err)?;
                // Where the line stops, and why (with many series the labels would pile up
                // at the top: the legend carries the same counts).
                if failed + beyond > 0 && series.len() <= MAX_END_LABELS {
                    let why = match (failed, beyond) {
                        (f, 0) => format!("{f} failed"),
                        (0, b) => format!("{b} beyond"),
                        (f, b) => format!("{f} failed, {b} beyond"),
                    };
                    let style = TextStyle::from((FAMILY, 14).into_font())
                        .color(&c)
                        .pos(Pos::new(HPos::Right, VPos::Bottom));
                    chart
                        .draw_series(std::iter::once(Text::new(
                            format!("stops at {end:.2}: {why}"),
                            (x_max * 0.99, end + 0.01),
                            style,
                        )))
                        .map_err(plot_err)?;
                }
            }
            entries.push(Entry {
                swatch: Swatch::Line,
                colour: c,
                label: label.clone(),
                detail: text,
            });
        }
        draw_legend(&legend, &entries)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_interpolates_and_failures_sort_last() {
        let s = sorted_errors([3.0, f64::INFINITY, 1.0, f64::NAN, 2.0].into_iter());
        assert_eq!(&s[..3], &[1.0, 2.0, 3.0]);
        assert!(s[3..].iter().all(|e| *e == f64::INFINITY));
        assert_eq!(quantile(&s, 0.5), Some(3.0));
        assert_eq!(quantile(&s[..4], 0.5), Some(2.5));
        assert_eq!(quantile(&s, 0.9), Some(f64::INFINITY));
        assert_eq!(quantile(&[], 0.5), None);
    }

    #[test]
    fn cdf_stops_below_one_with_failures_and_errors_beyond_the_axis() {
        let s = sorted_errors([1.0, 2.0, f64::INFINITY, 50.0].into_iter());
        let steps = cdf_steps(&s, 10.0);
        assert_eq!(steps.first(), Some(&(0.0, 0.0)));
        assert_eq!(steps.last(), Some(&(10.0, 0.5)));
        assert!(steps
            .windows(2)
            .all(|w| w[1].0 >= w[0].0 && w[1].1 >= w[0].1));
        let all = cdf_steps(&sorted_errors([1.0, 2.0].into_iter()), 10.0);
        assert_eq!(all.last(), Some(&(10.0, 1.0)));
    }

    #[test]
    fn binned_medians_need_enough_points_and_keep_failures() {
        let pts = [
            (1.0, 1.0),
            (2.0, 3.0),
            (3.0, 2.0),
            (6.0, 1.0),
            (7.0, f64::INFINITY),
            (8.0, f64::INFINITY),
            (12.0, 5.0),
        ];
        let m = binned_medians(&pts, 0.0);
        assert_eq!(m, vec![(2.5, 2.0), (7.5, f64::INFINITY)]);
    }

    #[test]
    fn axis_max_is_round_and_covers_the_value() {
        assert_eq!(axis_max(52.0, 5.0), 60.0);
        assert_eq!(axis_max(23.0, 5.0), 25.0);
        assert_eq!(axis_max(0.0, 5.0), 5.0);
        assert_eq!(axis_max(f64::INFINITY, 5.0), 5.0);
    }
}
