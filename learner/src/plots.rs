//! Training plots: three PNG files drawn from a run's `metrics.csv`, the pictures the seed
//! tutorial draws with matplotlib.
//!
//! - `train_returns.png`: the mean return of the episodes that finished in each update;
//! - `test_returns.png`: the greedy evaluation's mean return per evaluated update (filled
//!   markers on a line), partial evaluations that stopped early below the threshold as
//!   hollow markers (the mean of the episodes they finished), and the rolling mean;
//! - `losses.png`: policy loss and value loss per update, in two panels because their
//!   magnitudes differ by orders (a value loss of 60 next to a policy loss of 0.01).
//!
//! Every x axis is environment steps, which compares runs with different batch sizes.
//! The text is drawn by `ab_glyph` from the DejaVu Sans font embedded in the binary (the
//! `dejavu` crate), so nothing here needs a system font library or a font installed.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

pub const TRAIN_RETURNS_PNG: &str = "train_returns.png";
pub const TEST_RETURNS_PNG: &str = "test_returns.png";
pub const LOSSES_PNG: &str = "losses.png";

/// Pixel size of every plot.
const SIZE: (u32, u32) = (1000, 600);
const FONT: &str = "sans-serif";
const TRAIN_COLOR: RGBColor = RGBColor(31, 119, 180);
const TEST_COLOR: RGBColor = RGBColor(44, 160, 44);
const ROLLING_COLOR: RGBColor = RGBColor(148, 103, 189);
const PARTIAL_COLOR: RGBColor = RGBColor(255, 127, 14);
const THRESHOLD_COLOR: RGBColor = RGBColor(214, 39, 40);
const POLICY_COLOR: RGBColor = RGBColor(31, 119, 180);
const VALUE_COLOR: RGBColor = RGBColor(255, 127, 14);

/// The columns of `metrics.csv` that the plots use, one entry per update (row).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlotData {
    pub env_steps: Vec<f64>,
    pub train_return_mean: Vec<f64>,
    /// Mean return of the update's evaluation; NaN where that update was not evaluated.
    pub test_return: Vec<f64>,
    /// Whether that evaluation played all its episodes (false: it stopped early below the
    /// threshold, and `test_return` is the mean of the episodes it finished).
    pub test_complete: Vec<bool>,
    pub test_return_rolling: Vec<f64>,
    pub policy_loss: Vec<f64>,
    pub value_loss: Vec<f64>,
}

/// Reads the plotted columns of a `metrics.csv` (found by header name, so added or
/// reordered columns do not matter). Errors name the file and the line.
pub fn read_metrics(path: &Path) -> Result<PlotData, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines().enumerate();
    let header: Vec<&str> = match lines.next() {
        Some((_, h)) => h.split(',').map(str::trim).collect(),
        None => return Err(format!("{}: empty file", path.display())),
    };
    let column = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| format!("{}: no column '{name}' in the header", path.display()))
    };
    let cols = [
        column("env_steps")?,
        column("train_return_mean")?,
        column("test_return")?,
        column("test_return_rolling")?,
        column("policy_loss")?,
        column("value_loss")?,
    ];
    // Older metrics files have no test_complete column: their evaluations were complete
    // (partial ones were written as NaN).
    let complete_col = header.iter().position(|h| *h == "test_complete");
    let mut data = PlotData::default();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != header.len() {
            return Err(format!(
                "{} line {}: {} fields, the header has {}",
                path.display(),
                i + 1,
                fields.len(),
                header.len()
            ));
        }
        let mut v = [0f64; 6];
        for (dst, &c) in v.iter_mut().zip(&cols) {
            // Rust's f64 parser reads the "NaN" the learner writes.
            *dst = fields[c].parse().map_err(|_| {
                format!(
                    "{} line {}: '{}' in column '{}' is not a number",
                    path.display(),
                    i + 1,
                    fields[c],
                    header[c]
                )
            })?;
        }
        data.env_steps.push(v[0]);
        data.train_return_mean.push(v[1]);
        data.test_return.push(v[2]);
        data.test_complete
            .push(complete_col.is_none_or(|c| fields[c] == "1"));
        data.test_return_rolling.push(v[3]);
        data.policy_loss.push(v[4]);
        data.value_loss.push(v[5]);
    }
    Ok(data)
}

/// [`write_plots`] at the end of a run: says plainly when there is nothing to plot (the
/// run stopped before its first update), and prints why when plotting failed.
pub fn write_plots_or_say_why(run_dir: &Path, reward_threshold: f64) {
    let metrics = run_dir.join(crate::config::files::METRICS_FILE);
    if read_metrics(&metrics).is_ok_and(|d| d.env_steps.is_empty()) {
        println!("learner: no update was recorded, so there is nothing to plot");
        return;
    }
    if let Err(e) = write_plots(run_dir, reward_threshold) {
        eprintln!("learner: could not write the plots: {e}");
    }
}

/// Reads `run_dir/metrics.csv` and (re)writes `train_returns.png`, `test_returns.png` and
/// `losses.png` into `run_dir`; returns their paths. `reward_threshold` is drawn as a
/// horizontal line on both return plots.
pub fn write_plots(run_dir: &Path, reward_threshold: f64) -> Result<Vec<PathBuf>, String> {
    let metrics = run_dir.join(crate::config::files::METRICS_FILE);
    let data = read_metrics(&metrics)?;
    if data.env_steps.is_empty() {
        return Err(format!(
            "{}: no update recorded yet, nothing to plot",
            metrics.display()
        ));
    }
    let paths = [TRAIN_RETURNS_PNG, TEST_RETURNS_PNG, LOSSES_PNG].map(|f| run_dir.join(f));
    register_fonts()?;
    let with_path = |p: &Path, e: String| format!("{}: {e}", p.display());
    // The three at once (drawing and compressing each takes ~10 ms, at the end of a run
    // whose command is timed): two on threads of their own, the third here.
    let results = std::thread::scope(|s| {
        let joined = |h: std::thread::ScopedJoinHandle<'_, Result<(), String>>| {
            h.join()
                .unwrap_or_else(|_| Err("drawing the plot panicked".into()))
        };
        let train = s.spawn(|| draw_train_returns(&paths[0], &data, reward_threshold));
        let test = s.spawn(|| draw_test_returns(&paths[1], &data, reward_threshold));
        let losses = draw_losses(&paths[2], &data);
        [joined(train), joined(test), losses]
    });
    for (result, path) in results.into_iter().zip(&paths) {
        result.map_err(|e| with_path(path, e))?;
    }
    Ok(paths.to_vec())
}

/// plotters' ab_glyph text looks fonts up by name in a process-wide table: fill it once.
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

/// `(x, y)` pairs with a finite y, in update order.
fn finite_points(xs: &[f64], ys: &[f64]) -> Vec<(f64, f64)> {
    xs.iter()
        .zip(ys)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (*x, *y))
        .collect()
}

/// A range that contains every finite value of `values`, with 5 % room on both sides and
/// never empty (a single value, or none, still gives a drawable range).
fn padded_range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.1 * lo.abs().max(1.0)
    };
    (lo - pad, hi + pad)
}

/// The env-step axis: from 0 to the last update's steps.
fn steps_range(data: &PlotData) -> (f64, f64) {
    let max = data
        .env_steps
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    (0.0, if max > 0.0 { max * 1.02 } else { 1.0 })
}

/// 1500 → "1.5k", 2000000 → "2M": readable env-step tick labels.
fn format_steps(v: f64) -> String {
    let a = v.abs();
    let (scaled, suffix) = if a >= 1e6 {
        (v / 1e6, "M")
    } else if a >= 1e3 {
        (v / 1e3, "k")
    } else {
        (v, "")
    };
    let s = format!("{scaled:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    format!("{s}{suffix}")
}

/// Decimals for tick labels on an axis spanning `span`: about two significant digits of
/// the tick step, the same for every tick (so "50" and "450", not "50.0" and "450").
fn tick_decimals(span: f64) -> usize {
    if !(span.is_finite() && span > 0.0) {
        return 1;
    }
    ((-span.log10()).ceil() + 1.0).clamp(0.0, 8.0) as usize
}

/// Raises the top of `(lo, hi)` so that a legend of `rows` entries in the upper corner of a
/// plot `plot_px` pixels high sits above every data point.
fn with_legend_room((lo, hi): (f64, f64), plot_px: f64, rows: usize) -> (f64, f64) {
    let legend_px = rows as f64 * 22.0 + 26.0;
    let frac = legend_px / (plot_px - legend_px).max(legend_px);
    (lo, hi + (hi - lo) * frac)
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

type Chart<'a> = ChartContext<
    'a,
    BitMapBackend<'a>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A chart with the house style: caption, axis descriptions, env-step tick labels.
fn chart<'a>(
    area: &DrawingArea<BitMapBackend<'a>, Shift>,
    caption: &str,
    caption_size: u32,
    x: (f64, f64),
    y: (f64, f64),
    y_desc: &str,
    legend_rows: usize,
) -> Result<Chart<'a>, String> {
    // The plot's height: the area less caption, margins and the x label area.
    let plot_px = area.dim_in_pixel().1 as f64 - (caption_size as f64 + 10.0) - 32.0 - 56.0;
    let y = with_legend_room(y, plot_px, legend_rows);
    let decimals = tick_decimals(y.1 - y.0);
    let y_label = move |v: &f64| format!("{v:.decimals$}");
    let mut chart = ChartBuilder::on(area)
        .caption(
            caption,
            (FONT, caption_size).into_font().style(FontStyle::Bold),
        )
        .margin(16)
        .x_label_area_size(56)
        .y_label_area_size(80)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("environment steps")
        .y_desc(y_desc)
        .x_label_formatter(&|v| format_steps(*v))
        .y_label_formatter(&y_label)
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 19))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()
        .map_err(err)?;
    Ok(chart)
}

fn draw_threshold(chart: &mut Chart<'_>, x: (f64, f64), threshold: f64) -> Result<(), String> {
    if !threshold.is_finite() {
        return Ok(());
    }
    let style = THRESHOLD_COLOR.stroke_width(2);
    chart
        .draw_series(DashedLineSeries::new(
            [(x.0, threshold), (x.1, threshold)],
            10,
            6,
            style,
        ))
        .map_err(err)?
        .label(format!("reward threshold ({threshold})"))
        .legend(move |(px, py)| PathElement::new(vec![(px, py), (px + 24, py)], style));
    Ok(())
}

fn draw_legend(chart: &mut Chart<'_>, position: SeriesLabelPosition) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, 17))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .margin(10)
        .draw()
        .map_err(err)
}

/// Markers are drawn on the points of a line only while they can be told apart.
const MAX_MARKED_POINTS: usize = 60;

/// Draws `points` joined by straight segments, each its own two-point path (plotters' thick
/// polylines grow spikes at sharp turns), with a dot of radius `dot` on every point when
/// there are few, and names the line `label` in the legend.
fn draw_line(
    chart: &mut Chart<'_>,
    points: &[(f64, f64)],
    color: RGBColor,
    dot: u32,
    label: &str,
) -> Result<(), String> {
    let style = color.stroke_width(2);
    chart
        .draw_series(
            points
                .windows(2)
                .map(|w| PathElement::new(vec![w[0], w[1]], style)),
        )
        .map_err(err)?
        .label(label)
        .legend(move |(px, py)| PathElement::new(vec![(px, py), (px + 24, py)], style));
    if dot > 0 && (points.len() <= MAX_MARKED_POINTS || points.len() == 1) {
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, dot, color.filled())))
            .map_err(err)?;
    }
    Ok(())
}

fn draw_train_returns(path: &Path, data: &PlotData, threshold: f64) -> Result<(), String> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let points = finite_points(&data.env_steps, &data.train_return_mean);
    let x = steps_range(data);
    let y = padded_range(points.iter().map(|p| p.1).chain([0.0, threshold.max(0.0)]));
    let mut chart = chart(
        &root,
        "Training return per update",
        28,
        x,
        y,
        "mean return of the update's episodes",
        2,
    )?;
    draw_line(
        &mut chart,
        &points,
        TRAIN_COLOR,
        3,
        "train return (mean per update)",
    )?;
    draw_threshold(&mut chart, x, threshold)?;
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present().map_err(err)
}

fn draw_test_returns(path: &Path, data: &PlotData, threshold: f64) -> Result<(), String> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let evaluated = |complete: bool| -> Vec<(f64, f64)> {
        data.env_steps
            .iter()
            .zip(&data.test_return)
            .zip(&data.test_complete)
            .filter(|((x, y), c)| x.is_finite() && y.is_finite() && **c == complete)
            .map(|((x, y), _)| (*x, *y))
            .collect()
    };
    let (points, partial) = (evaluated(true), evaluated(false));
    let rolling = finite_points(&data.env_steps, &data.test_return_rolling);
    let x = steps_range(data);
    let y = padded_range(
        points
            .iter()
            .chain(&partial)
            .chain(&rolling)
            .map(|p| p.1)
            .chain([0.0, threshold.max(0.0)]),
    );
    let mut chart = chart(
        &root,
        "Greedy evaluation return per update",
        28,
        x,
        y,
        "mean return over the evaluation episodes",
        if rolling.is_empty() { 2 } else { 3 },
    )?;
    draw_line(
        &mut chart,
        &points,
        TEST_COLOR,
        4,
        "test return (greedy, mean of all evaluation episodes)",
    )?;
    if !partial.is_empty() {
        // Hollow markers: the mean of the episodes a stopped evaluation finished (its
        // shorter ones), a lower estimate, not the evaluation's mean.
        let style = PARTIAL_COLOR.stroke_width(2);
        chart
            .draw_series(partial.iter().map(|&p| Circle::new(p, 4, style)))
            .map_err(err)?
            .label("partial evaluation (stopped below the threshold; mean of finished episodes)")
            .legend(move |(px, py)| Circle::new((px + 12, py), 4, style));
    }
    if !rolling.is_empty() {
        draw_line(
            &mut chart,
            &rolling,
            ROLLING_COLOR,
            0,
            "rolling mean of the test returns",
        )?;
    }
    draw_threshold(&mut chart, x, threshold)?;
    if points.is_empty() && partial.is_empty() {
        let (w, h) = root.dim_in_pixel();
        root.draw(&Text::new(
            "no evaluation yet",
            (w as i32 / 2 - 130, h as i32 / 2),
            (FONT, 24).into_font().color(&RGBColor(120, 120, 120)),
        ))
        .map_err(err)?;
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present().map_err(err)
}

fn draw_losses(path: &Path, data: &PlotData) -> Result<(), String> {
    let root = BitMapBackend::new(path, (SIZE.0, SIZE.1 * 3 / 2)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let body = root
        .titled(
            "Losses per update",
            (FONT, 28).into_font().style(FontStyle::Bold),
        )
        .map_err(err)?;
    let panels = body.split_evenly((2, 1));
    let x = steps_range(data);
    let series = [
        ("policy loss", &data.policy_loss, POLICY_COLOR),
        ("value loss", &data.value_loss, VALUE_COLOR),
    ];
    for (panel, (name, values, color)) in panels.iter().zip(series) {
        let points = finite_points(&data.env_steps, values);
        let y = padded_range(points.iter().map(|p| p.1));
        let title = format!("{}{}", name[..1].to_uppercase(), &name[1..]);
        let mut chart = chart(panel, &title, 22, x, y, name, 1)?;
        draw_line(&mut chart, &points, color, 3, name)?;
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    }
    root.present().map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "update,env_steps,episodes,wall_seconds,train_return_mean,test_return,test_return_rolling,policy_loss,value_loss,entropy,approx_kl,clip_fraction,explained_variance,grad_norm,learning_rate,epochs,steps_per_second,policy_lag,rejected_rollouts,stale_rollouts";

    fn metrics_csv(rows: usize) -> String {
        let mut s = format!("{HEADER}\n");
        for u in 1..=rows {
            let test = if u % 3 == 0 {
                format!("{:.1}", 40.0 * u as f64)
            } else {
                "NaN".into()
            };
            s += &format!(
                "{u},{},{},{},{:.3},{test},{test},{:.5},{:.4},0.68,0.01,0.1,0.5,1.0,2.5e-3,4,30000.0,0.000,0,0\n",
                u * 1024,
                u * 20,
                u as f64 * 0.05,
                20.0 + 30.0 * u as f64,
                -0.01 + 0.002 * u as f64,
                70.0 - 3.0 * u as f64,
            );
        }
        s
    }

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("proxima-plots-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// Decodes a PNG fully; returns its size.
    fn decode_png(path: &Path) -> (u32, u32) {
        let file = std::fs::File::open(path).unwrap();
        let mut reader = png::Decoder::new(std::io::BufReader::new(file))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        // Not a blank canvas: a plot has many non-white pixels (lines, text, grid).
        let non_white = buf[..info.buffer_size()]
            .chunks(info.color_type.samples())
            .filter(|px| px.iter().take(3).any(|&c| c < 200))
            .count();
        assert!(
            non_white > 2000,
            "{}: only {non_white} dark pixels",
            path.display()
        );
        (info.width, info.height)
    }

    #[test]
    fn writes_three_decodable_plots() {
        let dir = temp_dir("ok");
        std::fs::write(dir.join("metrics.csv"), metrics_csv(12)).unwrap();
        let paths = write_plots(&dir, 475.0).unwrap();
        let names: Vec<_> = paths
            .iter()
            .map(|p| p.file_name().unwrap().to_str().unwrap().to_string())
            .collect();
        assert_eq!(names, [TRAIN_RETURNS_PNG, TEST_RETURNS_PNG, LOSSES_PNG]);
        for p in &paths {
            assert_eq!(p.parent().unwrap(), dir);
            assert!(
                std::fs::metadata(p).unwrap().len() > 10_000,
                "{}",
                p.display()
            );
        }
        assert_eq!(decode_png(&paths[0]), SIZE);
        assert_eq!(decode_png(&paths[1]), SIZE);
        assert_eq!(decode_png(&paths[2]), (SIZE.0, SIZE.1 * 3 / 2));
        // Writing again replaces the files.
        write_plots(&dir, 475.0).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn single_row_and_no_evaluation_still_plot() {
        let dir = temp_dir("one");
        std::fs::write(dir.join("metrics.csv"), metrics_csv(1)).unwrap();
        let data = read_metrics(&dir.join("metrics.csv")).unwrap();
        assert!(data.test_return[0].is_nan());
        for p in write_plots(&dir, 475.0).unwrap() {
            decode_png(&p);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_metrics_are_clear_errors() {
        let dir = temp_dir("bad");
        let e = write_plots(&dir, 475.0).unwrap_err();
        assert!(e.contains("metrics.csv"), "{e}");
        std::fs::write(dir.join("metrics.csv"), format!("{HEADER}\n")).unwrap();
        let e = write_plots(&dir, 475.0).unwrap_err();
        assert!(e.contains("no update recorded"), "{e}");
        let mut csv = metrics_csv(2);
        csv = csv.replacen("2048", "lots", 1);
        std::fs::write(dir.join("metrics.csv"), csv).unwrap();
        let e = write_plots(&dir, 475.0).unwrap_err();
        assert!(e.contains("line 3") && e.contains("env_steps"), "{e}");
        std::fs::write(dir.join("metrics.csv"), "update,env_steps\n1,2\n").unwrap();
        let e = write_plots(&dir, 475.0).unwrap_err();
        assert!(e.contains("no column"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn tick_labels() {
        assert_eq!(format_steps(0.0), "0");
        assert_eq!(format_steps(1500.0), "1.5k");
        assert_eq!(format_steps(2_000_000.0), "2M");
        assert_eq!(tick_decimals(550.0), 0);
        assert_eq!(tick_decimals(5.5), 1);
        assert_eq!(tick_decimals(0.0175), 3);
        assert_eq!(padded_range([5.0]), (4.5, 5.5));
        assert_eq!(padded_range([f64::NAN]), (0.0, 1.0));
    }
}
