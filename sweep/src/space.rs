//! The search space: grid values and random distributions over hyperparameters, the seed
//! list, and their expansion into configurations.
//!
//! Every value is kept as the text `launch` gets on its command line (`--name=VALUE`), so
//! what `sweep.toml`, `results.csv` and the tables show is exactly what each run was given.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A hyperparameter's value as `launch` receives it: `--name=VALUE`.
pub type Value = String;

/// How a random hyperparameter is drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Distribution {
    /// Uniform in `[lo, hi]`.
    Uniform([f64; 2]),
    /// `exp(uniform(ln lo, ln hi))`: uniform in orders of magnitude; `0 < lo < hi`.
    LogUniform([f64; 2]),
    /// An integer uniform in `lo..=hi`.
    IntUniform([i64; 2]),
    /// One of the listed values, each equally likely.
    Choice(Vec<Value>),
}

/// Significant digits a drawn float keeps (so values stay readable in names, tables and
/// plots; what is kept is exactly what launch gets).
pub const SIGNIFICANT_DIGITS: usize = 4;

impl Distribution {
    /// Parses the command-line form: `uniform:LO:HI`, `log_uniform:LO:HI`,
    /// `int_uniform:LO:HI` or `choice:A,B,C`.
    pub fn parse_flag(text: &str) -> Result<Self, String> {
        let (kind, rest) = text.split_once(':').ok_or_else(|| {
            format!("'{text}' is not KIND:ARGS (uniform:LO:HI, log_uniform:LO:HI, int_uniform:LO:HI or choice:A,B,...)")
        })?;
        let bounds = |rest: &str| -> Result<(String, String), String> {
            let parts: Vec<&str> = rest.split(':').collect();
            match parts.as_slice() {
                [lo, hi] => Ok((lo.trim().to_string(), hi.trim().to_string())),
                _ => Err(format!("'{text}': {kind} takes two bounds, {kind}:LO:HI")),
            }
        };
        let float = |s: &str| -> Result<f64, String> {
            s.parse::<f64>()
                .map_err(|_| format!("'{text}': '{s}' is not a number"))
        };
        let dist = match kind.trim() {
            "uniform" => {
                let (lo, hi) = bounds(rest)?;
                Self::Uniform([float(&lo)?, float(&hi)?])
            }
            "log_uniform" => {
                let (lo, hi) = bounds(rest)?;
                Self::LogUniform([float(&lo)?, float(&hi)?])
            }
            "int_uniform" => {
                let (lo, hi) = bounds(rest)?;
                let int = |s: &str| {
                    s.parse::<i64>()
                        .map_err(|_| format!("'{text}': '{s}' is not an integer"))
                };
                Self::IntUniform([int(&lo)?, int(&hi)?])
            }
            "choice" => Self::Choice(split_list(rest)),
            other => {
                return Err(format!(
                "'{text}': unknown distribution '{other}' (uniform, log_uniform, int_uniform or choice)"
            ))
            }
        };
        dist.check()?;
        Ok(dist)
    }

    /// Checks the bounds: finite, `lo <= hi` (`0 < lo` for log_uniform), a non-empty choice.
    pub fn check(&self) -> Result<(), String> {
        match self {
            Self::Uniform([lo, hi]) => {
                if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                    return Err(format!(
                        "uniform needs finite bounds with lo <= hi, got [{lo}, {hi}]"
                    ));
                }
            }
            Self::LogUniform([lo, hi]) => {
                if !(lo.is_finite() && hi.is_finite() && *lo > 0.0 && lo <= hi) {
                    return Err(format!(
                        "log_uniform needs finite bounds with 0 < lo <= hi, got [{lo}, {hi}]"
                    ));
                }
            }
            Self::IntUniform([lo, hi]) => {
                if lo > hi {
                    return Err(format!("int_uniform needs lo <= hi, got [{lo}, {hi}]"));
                }
            }
            Self::Choice(v) => {
                if v.is_empty() {
                    return Err("choice needs at least one value".into());
                }
            }
        }
        Ok(())
    }

    /// Draws one value.
    pub fn sample(&self, rng: &mut SplitMix64) -> Value {
        match self {
            Self::Uniform([lo, hi]) => {
                let x = lo + rng.next_f64() * (hi - lo);
                round_within(x, *lo, *hi)
            }
            Self::LogUniform([lo, hi]) => {
                let (a, b) = (lo.ln(), hi.ln());
                let x = (a + rng.next_f64() * (b - a)).exp().clamp(*lo, *hi);
                round_within(x, *lo, *hi)
            }
            Self::IntUniform([lo, hi]) => {
                let span = (*hi as i128 - *lo as i128 + 1) as u128;
                let k = (rng.next_u64() as u128 * span) >> 64;
                (*lo as i128 + k as i128).to_string()
            }
            Self::Choice(values) => {
                let k = ((rng.next_u64() as u128 * values.len() as u128) >> 64) as usize;
                values[k].clone()
            }
        }
    }

    /// True for log_uniform: its plots use a logarithmic axis.
    pub fn is_log(&self) -> bool {
        matches!(self, Self::LogUniform(_))
    }
}

/// `x` rounded to [`SIGNIFICANT_DIGITS`], or `x` itself where rounding would leave `[lo, hi]`;
/// written as Rust's shortest text that reads back as the same f64.
fn round_within(x: f64, lo: f64, hi: f64) -> Value {
    let rounded: f64 = format!("{:.*e}", SIGNIFICANT_DIGITS - 1, x)
        .parse()
        .unwrap_or(x);
    let v = if (lo..=hi).contains(&rounded) {
        rounded
    } else {
        x
    };
    format_f64(v)
}

/// A float as launch's flag parser reads it back exactly (Rust's shortest round-trip form).
pub fn format_f64(v: f64) -> String {
    let s = format!("{v}");
    // 1e-10 prints as 0.0000000001: fine for clap, but long; the exponent form then.
    let e = format!("{v:e}");
    if s.len() > 10 && e.len() < s.len() {
        e
    } else {
        s
    }
}

/// `a,b,c` → `["a", "b", "c"]` (items trimmed, empty items dropped).
pub fn split_list(text: &str) -> Vec<Value> {
    text.split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect()
}

/// SplitMix64 (Steele, Lea and Flood 2014): a tiny generator whose sequence for a seed is
/// fixed forever, so a random search is reproducible from its sampler seed with any build.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// Parses a seed list: `3`, `1-3`, `1,2,5` or `1-3,7,10-12`, in the order given.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>, String> {
    let mut seeds = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let int = |s: &str| {
            s.trim()
                .parse::<u64>()
                .map_err(|_| format!("seeds '{text}': '{s}' is not a non-negative integer"))
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (int(a)?, int(b)?);
                if a > b {
                    return Err(format!("seeds '{text}': range {a}-{b} is empty"));
                }
                if b - a >= 100_000 {
                    return Err(format!("seeds '{text}': range {a}-{b} is too long"));
                }
                seeds.extend(a..=b);
            }
            None => seeds.push(int(part)?),
        }
    }
    check_seeds(&seeds).map_err(|e| format!("seeds '{text}': {e}"))?;
    Ok(seeds)
}

/// A seed list is non-empty and has no repeats.
pub fn check_seeds(seeds: &[u64]) -> Result<(), String> {
    if seeds.is_empty() {
        return Err("no seeds given".into());
    }
    let mut sorted = seeds.to_vec();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(format!("seed {} is listed twice", w[0]));
    }
    Ok(())
}

/// What varies between configurations: a grid (every combination) and random
/// distributions (`samples` draws per grid point), each over distinct hyperparameters.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Space {
    /// Name → the values to try; names in sorted order, the last varies fastest.
    pub grid: BTreeMap<String, Vec<Value>>,
    /// Name → its distribution; drawn in sorted name order.
    pub random: BTreeMap<String, Distribution>,
    /// Random draws per grid point (1 when there is no random parameter).
    pub samples: u32,
    /// Seed of the sampler ([`SplitMix64`]).
    pub sampler_seed: u64,
}

/// One point of the space: a value for every swept hyperparameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Configuration {
    /// `c0`, `c1`, ... (zero-padded to the same width).
    pub id: String,
    /// Swept hyperparameter → value.
    pub values: BTreeMap<String, Value>,
}

impl Space {
    /// The swept hyperparameters: grid names, then random names.
    pub fn parameters(&self) -> Vec<String> {
        self.grid
            .keys()
            .chain(self.random.keys())
            .cloned()
            .collect()
    }

    /// Checks the space on its own (names are checked against the configuration elsewhere).
    pub fn check(&self) -> Result<(), String> {
        for (name, values) in &self.grid {
            if values.is_empty() {
                return Err(format!("grid {name}: no values"));
            }
            let mut seen = values.clone();
            seen.sort();
            if let Some(w) = seen.windows(2).find(|w| w[0] == w[1]) {
                return Err(format!("grid {name}: value '{}' is listed twice", w[0]));
            }
            if self.random.contains_key(name) {
                return Err(format!(
                    "{name} is both in the grid and random; give it once"
                ));
            }
        }
        for (name, d) in &self.random {
            d.check().map_err(|e| format!("random {name}: {e}"))?;
        }
        if self.random.is_empty() && self.samples > 1 {
            return Err(format!(
                "samples = {} needs at least one random parameter (--random NAME=DIST)",
                self.samples
            ));
        }
        if !self.random.is_empty() && self.samples == 0 {
            return Err(
                "a random search needs samples >= 1 (--samples N, or samples = N in [random])"
                    .into(),
            );
        }
        let n = self.count();
        if n > 100_000 {
            return Err(format!("the space has {n} configurations; at most 100000"));
        }
        Ok(())
    }

    /// Configurations in the space: the grid's product times `samples`.
    pub fn count(&self) -> u64 {
        let grid: u64 = self
            .grid
            .values()
            .map(|v| v.len() as u64)
            .fold(1u64, |a, b| a.saturating_mul(b));
        grid.saturating_mul(self.samples.max(1) as u64)
    }

    /// Every configuration, in order: grid points (the last name varies fastest), each with
    /// `samples` random draws. The draws come from one [`SplitMix64`] seeded with
    /// `sampler_seed`, in this order, random names sorted: the same seed gives the same list.
    pub fn configurations(&self) -> Vec<Configuration> {
        let names: Vec<&String> = self.grid.keys().collect();
        let lists: Vec<&Vec<Value>> = self.grid.values().collect();
        let mut points: Vec<BTreeMap<String, Value>> = vec![BTreeMap::new()];
        for (name, values) in names.iter().zip(&lists) {
            let mut next = Vec::with_capacity(points.len() * values.len());
            for p in &points {
                for v in values.iter() {
                    let mut q = p.clone();
                    q.insert((*name).clone(), v.clone());
                    next.push(q);
                }
            }
            points = next;
        }
        let mut rng = SplitMix64::new(self.sampler_seed);
        let samples = if self.random.is_empty() {
            1
        } else {
            self.samples.max(1)
        };
        let mut out = Vec::new();
        for p in &points {
            for _ in 0..samples {
                let mut values = p.clone();
                for (name, d) in &self.random {
                    values.insert(name.clone(), d.sample(&mut rng));
                }
                out.push(values);
            }
        }
        let width = (out.len().max(1) - 1).to_string().len();
        out.into_iter()
            .enumerate()
            .map(|(i, values)| Configuration {
                id: format!("c{i:0width$}"),
                values,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(pairs: &[(&str, &[&str])]) -> BTreeMap<String, Vec<Value>> {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.iter().map(|s| s.to_string()).collect()))
            .collect()
    }

    #[test]
    fn grid_product_count_and_order() {
        let space = Space {
            grid: grid(&[
                ("learning_rate", &["0.0005", "0.001"]),
                ("batch_size", &["64", "128", "256"]),
            ]),
            samples: 1,
            ..Default::default()
        };
        space.check().unwrap();
        assert_eq!(space.count(), 6);
        let c = space.configurations();
        assert_eq!(c.len(), 6);
        assert_eq!(c[0].id, "c0");
        // Names sorted (batch_size before learning_rate); the last one varies fastest.
        let pairs: Vec<(String, String)> = c
            .iter()
            .map(|c| {
                (
                    c.values["batch_size"].clone(),
                    c.values["learning_rate"].clone(),
                )
            })
            .collect();
        assert_eq!(
            pairs[..3],
            [
                ("64".into(), "0.0005".into()),
                ("64".into(), "0.001".into()),
                ("128".into(), "0.0005".into())
            ]
        );
        // Every combination once.
        let mut set = pairs.clone();
        set.sort();
        set.dedup();
        assert_eq!(set.len(), 6);
        // Ids are zero-padded once there are more than ten.
        let big = Space {
            grid: grid(&[(
                "ppo_steps",
                &["1", "2", "3", "4", "5", "6", "7", "8", "9", "10", "11"],
            )]),
            samples: 1,
            ..Default::default()
        };
        let ids: Vec<String> = big.configurations().into_iter().map(|c| c.id).collect();
        assert_eq!((ids[0].as_str(), ids[10].as_str()), ("c00", "c10"));
    }

    #[test]
    fn an_empty_space_is_one_configuration() {
        let space = Space::default();
        space.check().unwrap();
        assert_eq!(space.count(), 1);
        let c = space.configurations();
        assert_eq!(c.len(), 1);
        assert!(c[0].values.is_empty());
    }

    #[test]
    fn random_sampling_is_reproducible_from_the_sampler_seed() {
        let mut random = BTreeMap::new();
        random.insert(
            "learning_rate".to_string(),
            Distribution::LogUniform([1e-4, 3e-3]),
        );
        random.insert(
            "hidden_dimensions".to_string(),
            Distribution::IntUniform([32, 128]),
        );
        random.insert(
            "activation".to_string(),
            Distribution::Choice(vec!["tanh".into(), "relu".into()]),
        );
        let space = |seed| Space {
            grid: grid(&[("ppo_steps", &["4", "8"])]),
            random: random.clone(),
            samples: 8,
            sampler_seed: seed,
        };
        space(7).check().unwrap();
        assert_eq!(space(7).count(), 16);
        let a = space(7).configurations();
        assert_eq!(a.len(), 16);
        assert_eq!(a, space(7).configurations());
        assert_ne!(a, space(8).configurations());
        // Each grid point gets `samples` draws, and the draws differ.
        assert!(a[..8].iter().all(|c| c.values["ppo_steps"] == "4"));
        let lrs: std::collections::BTreeSet<&String> =
            a.iter().map(|c| &c.values["learning_rate"]).collect();
        assert!(lrs.len() > 12, "{lrs:?}");
        // The sequence of SplitMix64 itself is fixed (first output for seed 0, from the
        // reference implementation).
        assert_eq!(SplitMix64::new(0).next_u64(), 0xE220_A839_7B1D_CDAF);
    }

    #[test]
    fn log_uniform_stays_within_bounds_and_spreads_over_the_decades() {
        let d = Distribution::LogUniform([1e-4, 3e-3]);
        let mut rng = SplitMix64::new(42);
        let mut xs: Vec<f64> = (0..20_000)
            .map(|_| d.sample(&mut rng).parse::<f64>().unwrap())
            .collect();
        assert!(xs.iter().all(|x| (1e-4..=3e-3).contains(x)));
        xs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        // The median of a log-uniform is the geometric mean of its bounds (5.48e-4).
        let median = xs[xs.len() / 2];
        let geo = (1e-4f64 * 3e-3).sqrt();
        assert!(
            (median / geo - 1.0).abs() < 0.05,
            "median {median}, expected ~{geo}"
        );
        // Four significant digits at most.
        let v = d.sample(&mut rng);
        let digits = v
            .trim_start_matches("0.")
            .trim_start_matches('0')
            .split('e')
            .next()
            .unwrap()
            .replace('.', "");
        assert!(digits.len() <= SIGNIFICANT_DIGITS, "{v}");
        // Degenerate bounds still work.
        let one = Distribution::LogUniform([2e-3, 2e-3]);
        assert_eq!(one.sample(&mut rng), "0.002");
    }

    #[test]
    fn uniform_int_and_choice_stay_within_their_sets() {
        let mut rng = SplitMix64::new(1);
        let u = Distribution::Uniform([0.0, 0.02]);
        let i = Distribution::IntUniform([32, 34]);
        let c = Distribution::Choice(vec!["tanh".into(), "relu".into()]);
        let mut ints = std::collections::BTreeSet::new();
        let mut choices = std::collections::BTreeSet::new();
        for _ in 0..2000 {
            let x: f64 = u.sample(&mut rng).parse().unwrap();
            assert!((0.0..=0.02).contains(&x));
            ints.insert(i.sample(&mut rng));
            choices.insert(c.sample(&mut rng));
        }
        assert_eq!(ints.into_iter().collect::<Vec<_>>(), ["32", "33", "34"]);
        assert_eq!(choices.len(), 2);
    }

    #[test]
    fn distributions_parse_from_flags_and_refuse_bad_bounds() {
        assert_eq!(
            Distribution::parse_flag("log_uniform:1e-4:3e-3").unwrap(),
            Distribution::LogUniform([1e-4, 3e-3])
        );
        assert_eq!(
            Distribution::parse_flag("int_uniform:32:128").unwrap(),
            Distribution::IntUniform([32, 128])
        );
        assert_eq!(
            Distribution::parse_flag("choice:tanh, relu").unwrap(),
            Distribution::Choice(vec!["tanh".into(), "relu".into()])
        );
        for bad in [
            "log_uniform:0:1",
            "log_uniform:1e-3",
            "uniform:2:1",
            "uniform:a:1",
            "int_uniform:1.5:3",
            "normal:0:1",
            "choice:",
            "0.1",
        ] {
            assert!(Distribution::parse_flag(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn seed_lists() {
        assert_eq!(parse_seeds("1-3").unwrap(), [1, 2, 3]);
        assert_eq!(parse_seeds("5").unwrap(), [5]);
        assert_eq!(parse_seeds("1-3,7, 10-11").unwrap(), [1, 2, 3, 7, 10, 11]);
        assert!(parse_seeds("3-1").is_err());
        assert!(parse_seeds("1,1").is_err());
        assert!(parse_seeds("").is_err());
        assert!(parse_seeds("-1").is_err());
        assert!(parse_seeds("a").is_err());
    }

    #[test]
    fn a_space_with_conflicts_is_refused() {
        let mut random = BTreeMap::new();
        random.insert(
            "learning_rate".to_string(),
            Distribution::Uniform([0.001, 0.002]),
        );
        let both = Space {
            grid: grid(&[("learning_rate", &["0.001"])]),
            random: random.clone(),
            samples: 2,
            ..Default::default()
        };
        assert!(both.check().unwrap_err().contains("both"));
        let no_samples = Space {
            random,
            samples: 0,
            ..Default::default()
        };
        assert!(no_samples.check().unwrap_err().contains("samples"));
        let twice = Space {
            grid: grid(&[("batch_size", &["64", "64"])]),
            samples: 1,
            ..Default::default()
        };
        assert!(twice.check().unwrap_err().contains("twice"));
    }

    #[test]
    fn floats_are_written_so_they_read_back_exactly() {
        for v in [0.001, 2.5e-3, 1e-10, 0.1 + 0.2, 475.0, 100000.0] {
            assert_eq!(format_f64(v).parse::<f64>().unwrap(), v);
        }
        assert_eq!(format_f64(0.001), "0.001");
        assert_eq!(format_f64(1e-10), "1e-10");
    }
}
