//! The sweep's plots: for each swept hyperparameter, environment steps to solved and seconds
//! to solved against its value (`steps_vs_<name>.png`, `seconds_vs_<name>.png`): one point per
//! member (seed), a line through the median of each value, and members that did not solve
//! drawn as crosses in a band above the points.
//!
//! Numeric values get a numeric axis (logarithmic when the values span 20x or more, or the
//! distribution was log_uniform); other values (activation names, booleans) one slot each.
//! With several swept names, each plot pools the members of every other name's values.
//! Text is drawn with the DejaVu Sans font embedded in the binary, as the learner's plots.

use crate::results::{median, MemberResult, Status};
use crate::space::{Configuration, Value};
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const SIZE: (u32, u32) = (1000, 600);
const FONT: &str = "sans-serif";
const POINT_COLOR: RGBColor = RGBColor(31, 119, 180);
const MEDIAN_COLOR: RGBColor = RGBColor(255, 127, 14);
const UNSOLVED_COLOR: RGBColor = RGBColor(214, 39, 40);

/// What a plot's y axis shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// `env_steps` of summary.json for a solved run.
    Steps,
    /// `wall_seconds` of summary.json for a solved run.
    Seconds,
}

impl Metric {
    fn file(self, param: &str) -> String {
        match self {
            Self::Steps => format!("steps_vs_{param}.png"),
            Self::Seconds => format!("seconds_vs_{param}.png"),
        }
    }
    fn y_desc(self) -> &'static str {
        match self {
            Self::Steps => "environment steps to solved",
            Self::Seconds => "seconds to solved (learner clock)",
        }
    }
    fn title(self) -> &'static str {
        match self {
            Self::Steps => "Environment steps to solved",
            Self::Seconds => "Seconds to solved",
        }
    }
    fn value(self, r: &MemberResult) -> Option<f64> {
        let s = r.summary.as_ref()?;
        (r.status == Status::Finished && s.solved).then_some(match self {
            Self::Steps => s.env_steps as f64,
            Self::Seconds => s.wall_seconds,
        })
    }
}

/// How a parameter's values are placed on the x axis.
#[derive(Debug, Clone, PartialEq)]
enum Axis {
    /// x = the value (log10 of it when `log`).
    Numeric { log: bool },
    /// x = the index of the value in this list.
    Categorical(Vec<Value>),
}

fn axis_for(values: &[Value], log_hint: bool) -> Axis {
    let nums: Option<Vec<f64>> = values.iter().map(|v| v.parse::<f64>().ok()).collect();
    match nums {
        Some(n) if n.iter().all(|x| x.is_finite()) => {
            let lo = n.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = n.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let log = lo > 0.0 && (log_hint || hi / lo >= 20.0);
            Axis::Numeric { log }
        }
        _ => {
            let mut list: Vec<Value> = Vec::new();
            for v in values {
                if !list.contains(v) {
                    list.push(v.clone());
                }
            }
            Axis::Categorical(list)
        }
    }
}

impl Axis {
    fn x(&self, v: &str) -> f64 {
        match self {
            Axis::Numeric { log } => {
                let x: f64 = v.parse().unwrap_or(f64::NAN);
                if *log {
                    x.log10()
                } else {
                    x
                }
            }
            Axis::Categorical(list) => list
                .iter()
                .position(|c| c == v)
                .map_or(f64::NAN, |i| i as f64),
        }
    }
}

fn register_fonts() -> Result<(), String> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        let regular =
            plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let bold = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
        regular.is_ok() && bold.is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err("the embedded DejaVu Sans font could not be loaded".into())
    }
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// A number in 3 significant digits without trailing zeros: 0.0005, 0.00123, 64, 1.5e+06.
fn short(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-5..1e6).contains(&a) {
        return format!("{v:.2e}");
    }
    let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A linear f64 axis with the ticks given (plotters' own float axes choose theirs).
struct TickedAxis {
    lo: f64,
    hi: f64,
    bold: Vec<f64>,
    light: Vec<f64>,
}

impl Ranged for TickedAxis {
    type ValueType = f64;
    type FormatOption = DefaultFormatting;
    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let t = if self.hi > self.lo {
            (v - self.lo) / (self.hi - self.lo)
        } else {
            0.5
        };
        limit.0 + ((limit.1 - limit.0) as f64 * t).round() as i32
    }
    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.light.clone()
        } else {
            self.bold.clone()
        }
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// The x axis' labelled ticks and its light grid lines, in axis coordinates: one tick per
/// category; 1, 2 and 5 times the powers of ten on a log axis (every digit when those are
/// too few); a 1-2-5 step on a linear axis.
fn x_ticks(axis: &Axis, lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>) {
    match axis {
        Axis::Categorical(list) => ((0..list.len()).map(|i| i as f64).collect(), Vec::new()),
        Axis::Numeric { log: true } => {
            let within = |digits: &[f64]| -> Vec<f64> {
                let mut v = Vec::new();
                for e in (lo.floor() as i32 - 1)..=(hi.ceil() as i32 + 1) {
                    for d in digits {
                        let x = (d * 10f64.powi(e)).log10();
                        if (lo..=hi).contains(&x) {
                            v.push(x);
                        }
                    }
                }
                v
            };
            let all = within(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
            let main = within(&[1.0, 2.0, 5.0]);
            (if main.len() >= 3 { main } else { all.clone() }, all)
        }
        Axis::Numeric { log: false } => {
            let raw = (hi - lo) / 8.0;
            let mag = 10f64.powf(raw.log10().floor());
            let step = [1.0, 2.0, 5.0, 10.0]
                .iter()
                .map(|m| m * mag)
                .find(|s| *s >= raw)
                .unwrap_or(10.0 * mag);
            let ticks = |step: f64| -> Vec<f64> {
                let first = (lo / step).ceil() as i64;
                let last = (hi / step).floor() as i64;
                (first..=last).map(|k| k as f64 * step).collect()
            };
            (ticks(step), ticks(step / 5.0))
        }
    }
}

/// Writes both plots for every swept parameter into `out`; returns their paths. Nothing is
/// drawn for a sweep without swept parameters or without finished members.
pub fn write_plots(
    out: &Path,
    params: &[String],
    log_hints: &[bool],
    configs: &[Configuration],
    results: &[MemberResult],
) -> Result<Vec<PathBuf>, String> {
    let done: Vec<&MemberResult> = results
        .iter()
        .filter(|r| r.status == Status::Finished)
        .collect();
    if params.is_empty() || done.is_empty() {
        return Ok(Vec::new());
    }
    register_fonts()?;
    let mut paths = Vec::new();
    for (pi, param) in params.iter().enumerate() {
        let values: Vec<Value> = configs
            .iter()
            .filter_map(|c| c.values.get(param).cloned())
            .collect();
        let axis = axis_for(&values, log_hints.get(pi).copied().unwrap_or(false));
        for metric in [Metric::Steps, Metric::Seconds] {
            let path = out.join(metric.file(param));
            draw(&path, param, &axis, metric, configs, &done)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            paths.push(path);
        }
    }
    Ok(paths)
}

fn draw(
    path: &Path,
    param: &str,
    axis: &Axis,
    metric: Metric,
    configs: &[Configuration],
    done: &[&MemberResult],
) -> Result<(), String> {
    let mut seeds: Vec<u64> = done.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    // (x, the member's value or None when it did not solve)
    let points: Vec<(f64, Option<f64>)> = done
        .iter()
        .filter_map(|r| {
            let v = configs[r.config].values.get(param)?;
            let x = axis.x(v);
            x.is_finite().then(|| (x, metric.value(r)))
        })
        .collect();
    let mut xs: Vec<f64> = points.iter().map(|p| p.0).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    // The members of one x sit side by side around it: (rank among them, their count).
    let ranks: Vec<(usize, usize)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let same = |q: &&(f64, Option<f64>)| q.0 == p.0;
            let rank = points[..i].iter().filter(same).count();
            (rank, points.iter().filter(same).count())
        })
        .collect();
    let widest = ranks.iter().map(|r| r.1).max().unwrap_or(1);
    let (x_lo, x_hi) = match axis {
        Axis::Categorical(list) => (-0.5, list.len() as f64 - 0.5),
        Axis::Numeric { .. } => {
            let (lo, hi) = (xs[0], xs[xs.len() - 1]);
            let pad = if hi > lo {
                0.08 * (hi - lo)
            } else {
                0.5 * lo.abs().max(0.1)
            };
            (lo - pad, hi + pad)
        }
    };
    // Members of one x are 1.5 % of the axis apart (less when there are many).
    let spread = (0.015 * (x_hi - x_lo)).min(0.3 * (x_hi - x_lo) / widest as f64);
    let offset =
        |(rank, count): (usize, usize)| (rank as f64 - (count as f64 - 1.0) / 2.0) * spread;
    let solved: Vec<(f64, f64)> = points
        .iter()
        .zip(&ranks)
        .filter_map(|((x, y), r)| y.map(|y| (x + offset(*r), y)))
        .collect();
    let y_max = solved.iter().map(|p| p.1).fold(0.0, f64::max);
    let y_max = if y_max > 0.0 { y_max } else { 1.0 };
    let any_unsolved = points.iter().any(|p| p.1.is_none());
    // Unsolved members: crosses in a band above the highest solved point.
    // The headroom keeps the legend (upper left) clear of the points.
    let band = y_max * 1.15;
    let y_hi = if any_unsolved {
        y_max * 1.5
    } else {
        y_max * 1.3
    };
    let unsolved: Vec<(f64, f64)> = points
        .iter()
        .zip(&ranks)
        .filter(|(p, _)| p.1.is_none())
        .map(|((x, _), r)| (x + offset(*r), band))
        .collect();
    // The median of each x over all its members (unsolved = never): drawn where finite.
    let medians: Vec<(f64, f64)> = xs
        .iter()
        .filter_map(|x| {
            let ys: Vec<f64> = points
                .iter()
                .filter(|p| p.0 == *x)
                .map(|p| p.1.unwrap_or(f64::INFINITY))
                .collect();
            median(&ys).filter(|m| m.is_finite()).map(|m| (*x, m))
        })
        .collect();

    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let n_seeds = seeds.len();
    let caption = format!(
        "{} vs {param} ({n_seeds} seed{} per configuration)",
        metric.title(),
        if n_seeds == 1 { "" } else { "s" }
    );
    let x_desc = match axis {
        Axis::Numeric { log: true } => format!("{param} (log scale)"),
        _ => param.to_string(),
    };
    let axis_for_labels = axis.clone();
    let x_label = move |v: &f64| match &axis_for_labels {
        Axis::Numeric { log: true } => short(10f64.powf(*v)),
        Axis::Numeric { log: false } => short(*v),
        Axis::Categorical(list) => {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < list.len() {
                list[i as usize].clone()
            } else {
                String::new()
            }
        }
    };
    let y_label = move |v: &f64| match metric {
        Metric::Steps => crate::results::thousands(*v),
        Metric::Seconds => short(*v),
    };
    let (bold, light) = x_ticks(axis, x_lo, x_hi);
    let x_range = TickedAxis {
        lo: x_lo,
        hi: x_hi,
        bold,
        light,
    };
    let mut chart: ChartContext<'_, BitMapBackend<'_>, Cartesian2d<TickedAxis, RangedCoordf64>> =
        ChartBuilder::on(&root)
            .caption(&caption, (FONT, 26).into_font().style(FontStyle::Bold))
            .margin(16)
            .x_label_area_size(56)
            .y_label_area_size(90)
            .build_cartesian_2d(x_range, 0.0..y_hi)
            .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(metric.y_desc())
        .x_label_formatter(&x_label)
        .y_label_formatter(&y_label)
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 19))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()
        .map_err(err)?;
    let median_style = MEDIAN_COLOR.stroke_width(3);
    chart
        .draw_series(
            medians
                .windows(2)
                .map(|w| PathElement::new(vec![w[0], w[1]], median_style)),
        )
        .map_err(err)?
        .label("median over seeds (unsolved = never)")
        .legend(move |(px, py)| PathElement::new(vec![(px, py), (px + 24, py)], median_style));
    chart
        .draw_series(medians.iter().map(|&p| {
            // A short bar at each median, as wide as its points.
            let half = spread * (widest as f64 / 2.0 + 0.5);
            PathElement::new(vec![(p.0 - half, p.1), (p.0 + half, p.1)], median_style)
        }))
        .map_err(err)?;
    chart
        .draw_series(
            solved
                .iter()
                .map(|&p| Circle::new(p, 5, POINT_COLOR.filled())),
        )
        .map_err(err)?
        .label("one member (seed)")
        .legend(|(px, py)| Circle::new((px + 12, py), 5, POINT_COLOR.filled()));
    if any_unsolved {
        chart
            .draw_series(
                unsolved
                    .iter()
                    .map(|&p| Cross::new(p, 6, UNSOLVED_COLOR.stroke_width(2))),
            )
            .map_err(err)?
            .label("did not solve (drawn above)")
            .legend(|(px, py)| Cross::new((px + 12, py), 6, UNSOLVED_COLOR.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font((FONT, 16))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .margin(10)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::RunSummary;

    #[test]
    fn axes_and_labels() {
        let v = |s: &[&str]| s.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        assert_eq!(
            axis_for(&v(&["0.0005", "0.001"]), false),
            Axis::Numeric { log: false }
        );
        assert_eq!(
            axis_for(&v(&["0.0001", "0.003"]), false),
            Axis::Numeric { log: true }
        );
        assert_eq!(
            axis_for(&v(&["0.001", "0.002"]), true),
            Axis::Numeric { log: true }
        );
        assert_eq!(
            axis_for(&v(&["tanh", "relu", "tanh"]), false),
            Axis::Categorical(v(&["tanh", "relu"]))
        );
        let (bold, _) = x_ticks(
            &Axis::Numeric { log: true },
            (2e-4f64).log10(),
            (4e-3f64).log10(),
        );
        let labels: Vec<String> = bold.iter().map(|v| short(10f64.powf(*v))).collect();
        assert_eq!(labels, ["0.0002", "0.0005", "0.001", "0.002"]);
        let (bold, _) = x_ticks(&Axis::Numeric { log: false }, 0.00046, 0.00104);
        let labels: Vec<String> = bold.iter().map(|v| short(*v)).collect();
        assert_eq!(
            labels,
            ["0.0005", "0.0006", "0.0007", "0.0008", "0.0009", "0.001"]
        );
        assert_eq!(short(0.0005), "0.0005");
        assert_eq!(short(0.00123456), "0.00123");
        assert_eq!(short(64.0), "64");
        assert_eq!(short(2.5), "2.5");
    }

    #[test]
    fn plots_are_written_for_each_parameter() {
        let configs: Vec<Configuration> = ["tanh", "relu"]
            .iter()
            .enumerate()
            .map(|(i, a)| Configuration {
                id: format!("c{i}"),
                values: [("activation".to_string(), a.to_string())].into(),
            })
            .collect();
        let results: Vec<MemberResult> = (0..6)
            .map(|i| MemberResult {
                member: format!("c{}-s{}", i % 2, i / 2),
                config: i % 2,
                seed: (i / 2) as u64,
                status: Status::Finished,
                attempts: 1,
                command_seconds: None,
                note: String::new(),
                summary: Some(RunSummary {
                    solved: i != 5,
                    stop_reason: "solved".into(),
                    env_steps: 10_000 + 1000 * i as u64,
                    updates: 10,
                    wall_seconds: 0.5 + 0.1 * i as f64,
                    eval_mean_return: Some(500.0),
                }),
            })
            .collect();
        let dir = std::env::temp_dir().join(format!("proxima-sweep-plots-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let paths =
            write_plots(&dir, &["activation".into()], &[false], &configs, &results).unwrap();
        assert_eq!(paths.len(), 2);
        for p in &paths {
            let bytes = std::fs::read(p).unwrap();
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
            assert!(
                bytes.len() > 10_000,
                "{}: {} bytes",
                p.display(),
                bytes.len()
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
