//! The one table every benchmark adds rows to, printed as plain text and written as JSON.

use crate::machine::Machine;
use crate::stats;
use serde::Serialize;
use std::fmt::Write as _;

/// One line of the table: a measured quantity of one case, summarised over its samples.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// `time`, `actor`, `learner` or `transport`.
    pub section: String,
    /// What was measured, e.g. `E = 8` or `minibatch 256`.
    pub case: String,
    /// The quantity, e.g. `env steps/s` or `latency p99`.
    pub metric: String,
    /// Unit of `median`, `min`, `max` and `samples`.
    pub unit: String,
    /// Median of `samples` (or the single value).
    pub median: f64,
    /// Smallest sample (NaN where it means nothing, e.g. a ratio of medians).
    pub min: f64,
    /// Largest sample.
    pub max: f64,
    /// Every sample, in measurement order (empty for derived rows).
    pub samples: Vec<f64>,
    /// Text shown instead of the numbers (e.g. `10/10` for a solve count).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub text: Option<String>,
}

impl Row {
    /// A row summarising `samples` (median, min, max).
    pub fn from_samples(
        section: &str,
        case: impl Into<String>,
        metric: &str,
        unit: &str,
        samples: Vec<f64>,
    ) -> Self {
        Self {
            section: section.into(),
            case: case.into(),
            metric: metric.into(),
            unit: unit.into(),
            median: stats::median(&samples),
            min: stats::min(&samples),
            max: stats::max(&samples),
            samples,
            text: None,
        }
    }

    /// A row of one derived value (no spread).
    pub fn value(section: &str, case: impl Into<String>, metric: &str, unit: &str, v: f64) -> Self {
        Self {
            section: section.into(),
            case: case.into(),
            metric: metric.into(),
            unit: unit.into(),
            median: v,
            min: f64::NAN,
            max: f64::NAN,
            samples: Vec::new(),
            text: None,
        }
    }

    /// Replaces the numeric cells with `text` (the numbers stay in the JSON).
    pub fn with_text(mut self, text: impl Into<String>) -> Self {
        self.text = Some(text.into());
        self
    }
}

/// The whole result of one `proxima-bench` invocation.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub machine: Machine,
    /// The command line that produced it.
    pub command: String,
    /// Unix seconds at the start.
    pub started_unix: u64,
    /// Seconds the whole invocation took.
    pub total_seconds: f64,
    /// /proc/loadavg (1, 5, 15 min) at the end.
    pub loadavg_end: String,
    pub rows: Vec<Row>,
    /// How each section measures (one line each), printed under the table.
    pub notes: Vec<String>,
}

/// A number as the table shows it: thousands separators from 100 up, else 3 significant
/// digits; empty for NaN.
pub fn fmt_num(x: f64) -> String {
    if x.is_nan() {
        return String::new();
    }
    if x.is_infinite() {
        return if x > 0.0 { "inf".into() } else { "-inf".into() };
    }
    let a = x.abs();
    if a >= 100.0 {
        let r = x.round() as i64;
        let digits = r.unsigned_abs().to_string();
        let mut out = String::new();
        for (i, ch) in digits.chars().enumerate() {
            if i > 0 && (digits.len() - i) % 3 == 0 {
                out.push(',');
            }
            out.push(ch);
        }
        if r < 0 {
            out.insert(0, '-');
        }
        out
    } else if a >= 10.0 {
        format!("{x:.1}")
    } else if a >= 1.0 {
        format!("{x:.2}")
    } else if a == 0.0 {
        "0".into()
    } else {
        let decimals = (2.0 - a.log10().floor()) as usize;
        format!("{x:.decimals$}")
    }
}

impl Report {
    /// The table as plain text: machine line, one header, one line per row, then the notes.
    pub fn to_text(&self) -> String {
        let header = ["section", "case", "metric", "median", "min", "max", "unit"];
        let mut cells: Vec<[String; 7]> = Vec::new();
        for r in &self.rows {
            let (med, lo, hi) = match &r.text {
                Some(t) => (t.clone(), String::new(), String::new()),
                None => (fmt_num(r.median), fmt_num(r.min), fmt_num(r.max)),
            };
            cells.push([
                r.section.clone(),
                r.case.clone(),
                r.metric.clone(),
                med,
                lo,
                hi,
                r.unit.clone(),
            ]);
        }
        let mut width = header.map(|h| h.chars().count());
        for c in &cells {
            for (w, s) in width.iter_mut().zip(c) {
                *w = (*w).max(s.chars().count());
            }
        }
        let line = |c: &[String; 7]| -> String {
            let mut s = String::new();
            for (i, (cell, w)) in c.iter().zip(width).enumerate() {
                let pad = w - cell.chars().count();
                // Numbers right-aligned, text left-aligned.
                if (3..=5).contains(&i) {
                    s.push_str(&" ".repeat(pad));
                    s.push_str(cell);
                } else {
                    s.push_str(cell);
                    if i < 6 {
                        s.push_str(&" ".repeat(pad));
                    }
                }
                if i < 6 {
                    s.push_str("  ");
                }
            }
            s.trim_end().to_string()
        };
        let mut out = String::new();
        let _ = writeln!(out, "machine: {}", self.machine.line());
        let _ = writeln!(out, "command: {}", self.command);
        let _ = writeln!(out);
        let _ = writeln!(out, "{}", line(&header.map(String::from)));
        let _ = writeln!(out, "{}", line(&width.map(|w| "-".repeat(w))));
        let mut last_section: Option<&str> = None;
        for (r, c) in self.rows.iter().zip(&cells) {
            if last_section.is_some_and(|s| s != r.section) {
                let _ = writeln!(out);
            }
            last_section = Some(&r.section);
            let _ = writeln!(out, "{}", line(c));
        }
        if !self.notes.is_empty() {
            let _ = writeln!(out);
            for n in &self.notes {
                let _ = writeln!(out, "- {n}");
            }
        }
        let _ = writeln!(
            out,
            "(total {:.0} s; load average 1/5/15 min at start {}, at end {})",
            self.total_seconds, self.machine.loadavg_start, self.loadavg_end
        );
        out
    }

    /// The report as pretty JSON (NaN becomes null).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a report serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_by_hand() {
        assert_eq!(fmt_num(1_234_567.4), "1,234,567");
        assert_eq!(fmt_num(-12_345.0), "-12,345");
        assert_eq!(fmt_num(100.0), "100");
        assert_eq!(fmt_num(12.34), "12.3");
        assert_eq!(fmt_num(1.234), "1.23");
        assert_eq!(fmt_num(0.01234), "0.0123");
        assert_eq!(fmt_num(0.0), "0");
        assert_eq!(fmt_num(f64::NAN), "");
    }

    #[test]
    fn table_lines_up() {
        let report = Report {
            machine: Machine::detect(1),
            command: "proxima-bench".into(),
            started_unix: 0,
            total_seconds: 1.0,
            loadavg_end: "0 0 0".into(),
            rows: vec![
                Row::from_samples(
                    "actor",
                    "E = 1",
                    "env steps/s",
                    "steps/s",
                    vec![1.0, 3.0, 2.0],
                ),
                Row::value(
                    "learner",
                    "minibatch 64",
                    "proxima / reference",
                    "ratio",
                    1.5,
                ),
                Row::value("time", "launch", "solved", "runs", 1.0).with_text("10/10"),
            ],
            notes: vec!["a note".into()],
        };
        let text = report.to_text();
        assert!(text.contains("E = 1"), "{text}");
        assert!(text.contains("10/10"));
        let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
        assert_eq!(json["rows"][0]["median"], 2.0);
        assert!(json["rows"][1]["min"].is_null());
    }
}
