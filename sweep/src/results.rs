//! Results: each run's `summary.json` as the sweep reads it, `results.csv` (one row per
//! member) and the table of medians per configuration.

use crate::space::{Configuration, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// The fields of a run's `summary.json` (written by the learner, `learner/src/summary.rs`)
/// that the sweep reports. Read by name, so fields added there do not matter.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    pub solved: bool,
    /// `solved`, `max_updates`, `max_env_steps`, `max_seconds`, `interrupted` or `failed: ...`.
    pub stop_reason: String,
    /// Environment steps (and updates) of the final policy: to solved, when solved.
    pub env_steps: u64,
    pub updates: u64,
    /// Seconds from the learner's start to the end of the run (the learner's clock).
    pub wall_seconds: f64,
    /// Mean return of the last greedy evaluation (`None`: none, or null in the file).
    pub eval_mean_return: Option<f64>,
}

impl RunSummary {
    /// Reads `dir/summary.json`.
    pub fn read(dir: &Path) -> Result<Self, String> {
        let path = dir.join(proxima_config::files::SUMMARY_FILE);
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::parse(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Parses the text of a `summary.json`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
        let field = |name: &str| v.get(name).ok_or_else(|| format!("no field '{name}'"));
        let u = |name: &str| {
            field(name)?
                .as_u64()
                .ok_or_else(|| format!("'{name}' is not a count"))
        };
        let stop_reason = match field("stop_reason")? {
            serde_json::Value::String(s) => s.clone(),
            serde_json::Value::Object(m) => m
                .iter()
                .next()
                .map(|(k, d)| format!("{k}: {}", d.as_str().unwrap_or_default()))
                .unwrap_or_default(),
            other => other.to_string(),
        };
        Ok(Self {
            solved: field("solved")?
                .as_bool()
                .ok_or("'solved' is not a boolean")?,
            stop_reason,
            env_steps: u("env_steps")?,
            updates: u("updates")?,
            wall_seconds: field("wall_seconds")?
                .as_f64()
                .ok_or("'wall_seconds' is not a number")?,
            eval_mean_return: v.get("eval_mean_return").and_then(|x| x.as_f64()),
        })
    }

    /// The run ended by itself (solved or a budget spent), not interrupted or failed: a
    /// result the sweep keeps.
    pub fn finished(&self) -> bool {
        self.stop_reason != "interrupted" && !self.stop_reason.starts_with("failed")
    }
}

/// Where a member stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Its run ended by itself; `summary` holds the result.
    Finished,
    /// Its launch failed twice (killed, or an abnormal exit).
    Failed,
    /// Stopped by the sweep's Ctrl-C; a restart reruns it.
    Interrupted,
    /// Not started (the sweep was stopped first).
    Pending,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Finished => "finished",
            Self::Failed => "failed",
            Self::Interrupted => "interrupted",
            Self::Pending => "pending",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        [
            Self::Finished,
            Self::Failed,
            Self::Interrupted,
            Self::Pending,
        ]
        .into_iter()
        .find(|x| x.as_str() == s)
    }
}

/// One member's row.
#[derive(Debug, Clone, PartialEq)]
pub struct MemberResult {
    /// `<configuration id>-s<seed>`; also its folder under `runs/`.
    pub member: String,
    /// Index into the sweep's configurations.
    pub config: usize,
    pub seed: u64,
    pub status: Status,
    /// Launches of this member (2 after a rerun); 0 when pending.
    pub attempts: u32,
    /// Seconds from spawning its launch to its exit, as the sweep measured them.
    pub command_seconds: Option<f64>,
    /// Why it failed, when it did.
    pub note: String,
    pub summary: Option<RunSummary>,
}

/// The header of `results.csv` for these swept parameters.
pub fn csv_header(params: &[String]) -> Vec<String> {
    let mut h = vec!["member".to_string(), "config".to_string()];
    h.extend(params.iter().cloned());
    h.extend(
        [
            "seed",
            "status",
            "solved",
            "stop_reason",
            "env_steps",
            "updates",
            "wall_seconds",
            "eval_mean_return",
            "attempts",
            "command_seconds",
            "note",
        ]
        .map(String::from),
    );
    h
}

/// A CSV field, quoted when it holds a comma, a quote or a line break (RFC 4180).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Splits one CSV line written by [`csv`] (quoted fields allowed).
pub fn split_csv_line(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            (c, _) => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// `results.csv`: one row per member, in member order. Floats are written in Rust's
/// shortest form that reads back as the same number (so they equal summary.json's).
pub fn csv(params: &[String], configs: &[Configuration], results: &[MemberResult]) -> String {
    let mut s = csv_header(params).join(",") + "\n";
    for r in results {
        let c = &configs[r.config];
        let mut row: Vec<String> = vec![r.member.clone(), c.id.clone()];
        row.extend(
            params
                .iter()
                .map(|p| c.values.get(p).cloned().unwrap_or_default()),
        );
        row.push(r.seed.to_string());
        row.push(r.status.as_str().into());
        match &r.summary {
            Some(m) => {
                row.push(m.solved.to_string());
                row.push(m.stop_reason.clone());
                row.push(m.env_steps.to_string());
                row.push(m.updates.to_string());
                row.push(format!("{}", m.wall_seconds));
                row.push(
                    m.eval_mean_return
                        .map(|x| format!("{x}"))
                        .unwrap_or_default(),
                );
            }
            None => row.extend(std::iter::repeat_n(String::new(), 6)),
        }
        row.push(r.attempts.to_string());
        row.push(
            r.command_seconds
                .map(|x| format!("{x:.3}"))
                .unwrap_or_default(),
        );
        row.push(r.note.clone());
        let row: Vec<String> = row.iter().map(|f| csv_field(f)).collect();
        s += &row.join(",");
        s += "\n";
    }
    s
}

/// Reads a `results.csv` into rows of column → text (for a resume's bookkeeping and tests).
pub fn read_csv(path: &Path) -> Result<Vec<BTreeMap<String, String>>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines();
    let header = split_csv_line(lines.next().ok_or("empty file")?);
    Ok(lines
        .filter(|l| !l.is_empty())
        .map(|l| header.iter().cloned().zip(split_csv_line(l)).collect())
        .collect())
}

/// The median of `v` (mean of the two middle values for an even count); `+inf` entries
/// stand for members that did not solve; `None` for an empty list.
pub fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    Some(if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    })
}

/// One configuration's line of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigRow {
    pub config: usize,
    /// Members with a result (finished or failed).
    pub n: usize,
    /// Members planned (seeds).
    pub planned: usize,
    pub solved: usize,
    pub failed: usize,
    /// Medians over the `n` members, a member that did not solve (or failed) counted as
    /// never solving: `None` unless more than half solved (the median is then a real
    /// member's, or the mean of two, and not a budget's).
    pub median_steps: Option<f64>,
    pub median_seconds: Option<f64>,
    /// Median of the final evaluation means of the finished members.
    pub median_eval: Option<f64>,
}

/// The steps and seconds to solved of a member, `+inf` when it did not solve.
fn to_solved(r: &MemberResult) -> (f64, f64) {
    match &r.summary {
        Some(s) if r.status == Status::Finished && s.solved => (s.env_steps as f64, s.wall_seconds),
        _ => (f64::INFINITY, f64::INFINITY),
    }
}

/// The table's rows, one per configuration, in configuration order.
pub fn medians(configs: &[Configuration], results: &[MemberResult]) -> Vec<ConfigRow> {
    (0..configs.len())
        .map(|ci| {
            let mine: Vec<&MemberResult> = results.iter().filter(|r| r.config == ci).collect();
            let done: Vec<&&MemberResult> = mine
                .iter()
                .filter(|r| matches!(r.status, Status::Finished | Status::Failed))
                .collect();
            let (steps, secs): (Vec<f64>, Vec<f64>) = done.iter().map(|r| to_solved(r)).unzip();
            let finite = |m: Option<f64>| m.filter(|x| x.is_finite());
            let evals: Vec<f64> = done
                .iter()
                .filter_map(|r| r.summary.as_ref().and_then(|s| s.eval_mean_return))
                .collect();
            ConfigRow {
                config: ci,
                n: done.len(),
                planned: mine.len(),
                solved: steps.iter().filter(|x| x.is_finite()).count(),
                failed: done.iter().filter(|r| r.status == Status::Failed).count(),
                median_steps: finite(median(&steps)),
                median_seconds: finite(median(&secs)),
                median_eval: median(&evals),
            }
        })
        .collect()
}

/// 15360 → "15,360".
pub fn thousands(v: f64) -> String {
    let s = format!("{:.0}", v.round());
    let (sign, digits) = s.strip_prefix('-').map_or(("", s.as_str()), |d| ("-", d));
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    format!("{sign}{out}")
}

/// The table of medians as aligned text (also a Markdown table: `|` separated).
pub fn format_table(params: &[String], configs: &[Configuration], rows: &[ConfigRow]) -> String {
    let mut header: Vec<String> = vec!["config".into()];
    header.extend(params.iter().cloned());
    header.extend(["solved", "median steps", "median seconds", "median eval"].map(String::from));
    let mut lines: Vec<Vec<String>> = vec![header];
    for r in rows {
        let c = &configs[r.config];
        let mut line = vec![c.id.clone()];
        line.extend(
            params
                .iter()
                .map(|p| c.values.get(p).cloned().unwrap_or_default()),
        );
        let mut solved = format!("{}/{}", r.solved, r.n);
        if r.failed > 0 {
            solved += &format!(" ({} failed)", r.failed);
        }
        if r.n < r.planned {
            solved += &format!(" of {}", r.planned);
        }
        line.push(solved);
        let unsolved = if r.n == 0 { "" } else { "not solved" };
        line.push(
            r.median_steps
                .map(thousands)
                .unwrap_or_else(|| unsolved.into()),
        );
        line.push(
            r.median_seconds
                .map(|s| format!("{s:.2}"))
                .unwrap_or_else(|| unsolved.into()),
        );
        line.push(r.median_eval.map(|e| format!("{e:.1}")).unwrap_or_default());
        lines.push(line);
    }
    let cols = lines[0].len();
    let width: Vec<usize> = (0..cols)
        .map(|i| {
            lines
                .iter()
                .map(|l| l[i].chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    // Numbers align right, names left.
    let right = |i: usize| i > params.len();
    let mut out = String::new();
    for (li, l) in lines.iter().enumerate() {
        let cells: Vec<String> = l
            .iter()
            .enumerate()
            .map(|(i, c)| {
                if right(i) {
                    format!("{c:>w$}", w = width[i])
                } else {
                    format!("{c:<w$}", w = width[i])
                }
            })
            .collect();
        out += &format!("| {} |\n", cells.join(" | "));
        if li == 0 {
            let rule: Vec<String> = (0..cols)
                .map(|i| {
                    let dashes = "-".repeat(width[i].max(3));
                    if right(i) {
                        format!("{}:", &dashes[1..])
                    } else {
                        dashes
                    }
                })
                .collect();
            out += &format!("| {} |\n", rule.join(" | "));
        }
    }
    out
}

/// The swept parameter values of a configuration as `name=value ...`.
pub fn describe(values: &BTreeMap<String, Value>) -> String {
    values
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(id: &str, lr: &str) -> Configuration {
        Configuration {
            id: id.into(),
            values: [("learning_rate".to_string(), lr.to_string())].into(),
        }
    }

    fn result(
        config: usize,
        seed: u64,
        status: Status,
        solved: bool,
        steps: u64,
        secs: f64,
    ) -> MemberResult {
        MemberResult {
            member: format!("c{config}-s{seed}"),
            config,
            seed,
            status,
            attempts: 1,
            command_seconds: Some(secs + 0.3),
            note: String::new(),
            summary: (status == Status::Finished).then(|| RunSummary {
                solved,
                stop_reason: if solved { "solved" } else { "max_env_steps" }.into(),
                env_steps: steps,
                updates: steps / 1024,
                wall_seconds: secs,
                eval_mean_return: Some(if solved { 500.0 } else { 180.5 }),
            }),
        }
    }

    #[test]
    fn the_medians_table_of_a_hand_made_results_list() {
        let configs = vec![
            config("c0", "0.0005"),
            config("c1", "0.001"),
            config("c2", "0.003"),
        ];
        let results = vec![
            // c0: three solved: the middle one is the median.
            result(0, 1, Status::Finished, true, 20480, 0.9),
            result(0, 2, Status::Finished, true, 15360, 0.7),
            result(0, 3, Status::Finished, true, 30720, 1.4),
            // c1: two of three solved; the unsolved one counts as never: median = the larger
            // solved one.
            result(1, 1, Status::Finished, true, 10240, 0.5),
            result(1, 2, Status::Finished, false, 100352, 4.0),
            result(1, 3, Status::Finished, true, 12288, 0.6),
            // c2: one solved, one failed twice, one never started: no median.
            result(2, 1, Status::Finished, true, 8192, 0.4),
            result(2, 2, Status::Failed, false, 0, 0.0),
            result(2, 3, Status::Pending, false, 0, 0.0),
        ];
        let rows = medians(&configs, &results);
        assert_eq!(rows.len(), 3);
        assert_eq!((rows[0].solved, rows[0].n, rows[0].planned), (3, 3, 3));
        assert_eq!(rows[0].median_steps, Some(20480.0));
        assert_eq!(rows[0].median_seconds, Some(0.9));
        assert_eq!(rows[0].median_eval, Some(500.0));
        assert_eq!((rows[1].solved, rows[1].n), (2, 3));
        assert_eq!(rows[1].median_steps, Some(12288.0));
        assert_eq!(rows[1].median_seconds, Some(0.6));
        assert_eq!(rows[1].median_eval, Some(500.0));
        assert_eq!(
            (rows[2].solved, rows[2].n, rows[2].failed, rows[2].planned),
            (1, 2, 1, 3)
        );
        assert_eq!(rows[2].median_steps, None);
        let params = vec!["learning_rate".to_string()];
        let table = format_table(&params, &configs, &rows);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 5, "{table}");
        assert!(lines[0].contains("learning_rate") && lines[0].contains("median steps"));
        assert!(
            lines[2].contains(" 3/3 |") && lines[2].contains("20,480") && lines[2].contains("0.90"),
            "{table}"
        );
        assert!(
            lines[3].contains("2/3") && lines[3].contains("12,288") && lines[3].contains("0.60"),
            "{table}"
        );
        assert!(
            lines[4].contains("1/2 (1 failed) of 3") && lines[4].contains("not solved"),
            "{table}"
        );
        // Every line is as wide as the header.
        assert!(
            lines
                .iter()
                .all(|l| l.chars().count() == lines[0].chars().count()),
            "{table}"
        );
    }

    #[test]
    fn even_counts_average_the_middle_pair() {
        assert_eq!(median(&[1.0, 3.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[1.0, f64::INFINITY]), Some(f64::INFINITY));
        assert_eq!(median(&[]), None);
        assert_eq!(thousands(15360.0), "15,360");
        assert_eq!(thousands(999.0), "999");
        assert_eq!(thousands(1234567.0), "1,234,567");
    }

    #[test]
    fn csv_rows_carry_the_summary_and_read_back() {
        let configs = vec![config("c0", "0.0005")];
        let mut failed = result(0, 2, Status::Failed, false, 0, 0.0);
        failed.note = "killed by signal 9, twice, \"really\"".into();
        let results = vec![
            result(0, 1, Status::Finished, true, 20480, 0.8765432101),
            failed,
        ];
        let params = vec!["learning_rate".to_string()];
        let text = csv(&params, &configs, &results);
        let dir = std::env::temp_dir().join(format!("proxima-sweep-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("results.csv");
        std::fs::write(&path, &text).unwrap();
        let rows = read_csv(&path).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0]["member"], "c0-s1");
        assert_eq!(rows[0]["learning_rate"], "0.0005");
        assert_eq!(rows[0]["solved"], "true");
        assert_eq!(rows[0]["env_steps"], "20480");
        assert_eq!(
            rows[0]["wall_seconds"].parse::<f64>().unwrap(),
            0.8765432101
        );
        assert_eq!(rows[1]["status"], "failed");
        assert_eq!(rows[1]["solved"], "");
        assert_eq!(rows[1]["note"], "killed by signal 9, twice, \"really\"");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn summaries_parse_by_field_name() {
        let s = RunSummary::parse(
            r#"{"solved": false, "stop_reason": {"failed": "boom"}, "env_steps": 3072, "updates": 3,
                "updates_run": 3, "episodes": 10, "wall_seconds": 0.5, "eval_mean_return": null,
                "eval_episodes": 0, "eval_complete": false, "confirm_mean_return": null,
                "rejected_rollouts": 0, "stale_rollouts": 0, "a_new_field": 1}"#,
        )
        .unwrap();
        assert_eq!(s.stop_reason, "failed: boom");
        assert_eq!(s.eval_mean_return, None);
        assert!(!s.finished());
        let t = RunSummary::parse(
            r#"{"solved": true, "stop_reason": "solved", "env_steps": 15360, "updates": 15, "wall_seconds": 0.61, "eval_mean_return": 500.0}"#,
        )
        .unwrap();
        assert!(t.finished() && t.solved);
        assert!(RunSummary::parse(r#"{"solved": true}"#).is_err());
    }
}
