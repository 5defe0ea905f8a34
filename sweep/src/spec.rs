//! The sweep's specification: the command line ([`SweepArgs`]), the `--file` TOML format,
//! how the two merge, and [`SweepSpec`], the resolved form that `sweep.toml` records.
//!
//! Every hyperparameter name is checked against the configuration's own fields and every
//! configuration is checked by the configuration code that `launch` runs
//! ([`proxima_config::effective_config`]), with the values parsed by the same flag parser
//! (`PpoOverrides`' clap arguments), before anything starts.

use crate::space::{self, Configuration, Distribution, Space, Value};
use clap::{CommandFactory, Parser};
use proxima_config::{PpoOverrides, Preset};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Most actors `launch` accepts (`proxima_protocol::MAX_ACTORS`; sweep does not link the
/// protocol crate for one number, and launch checks it again).
pub const MAX_ACTORS: u32 = 64;

const LONG_ABOUT: &str = "Hyperparameter search over real runs: every member of the sweep is one \
`launch --quiet --seed S --run-dir OUT/runs/MEMBER [--hyperparameter=value ...]` child process.\n\n\
The space is a grid (--grid: every combination) and/or random distributions (--random, \
--samples draws per grid point), over any hyperparameter of launch (the names of \
`launch --help`, with _ or -), times a list of seeds (--seeds). The same can come from a TOML \
file (--file; flags override it). Every flag under Hyperparameters below sets that value for every \
member (--seed excepted: the seeds come from --seeds). Every name and every configuration is checked by the \
configuration code launch uses before anything starts: bad input is a one-line message and \
exit code 2.\n\n\
Members run --parallel at a time. A member whose launch is killed or fails is rerun once, then \
reported as failed. Ctrl-C stops the running members (SIGINT to their process groups), writes \
what is finished and exits 130; running the same command again resumes: members whose \
summary.json says they finished are not rerun.\n\n\
OUT receives sweep.toml (the resolved specification; a restart must match it), results.csv \
(one row per member, from each run's summary.json), table.txt (medians per configuration, \
also printed), steps_vs_NAME.png and seconds_vs_NAME.png per swept hyperparameter, runs/MEMBER/ \
(each run's directory) and logs/MEMBER.log (each launch's output).\n\n\
Exit code: 0 every member finished (solved or not), 1 a member failed twice, 2 bad arguments \
(nothing was started), 130 interrupted.";

const AFTER_HELP: &str = "Examples:\n  \
sweep --grid learning_rate=0.0005,0.001 --grid batch_size=64,128 --seeds 1-3 --env-id CartPole-v1 --out sweeps/lr\n  \
sweep --random learning_rate=log_uniform:1e-4:3e-3 --samples 8 --sampler-seed 1 --seeds 1-3 --out sweeps/lr-random\n  \
sweep --file sweep.toml\n\n\
A --file (paths in it are relative to its folder):\n  \
out = \"sweeps/lr\"          # --out\n  \
seeds = \"1-3\"              # --seeds (or a list: [1, 2, 3])\n  \
preset = \"fast\"            # --preset; also actors, parallel, config\n  \
[fixed]                    # the same value for every member\n  \
env_id = \"CartPole-v1\"\n  \
[grid]                     # every combination\n  \
batch_size = [64, 128]\n  \
[random]                   # `samples` draws per grid point, from the sampler's `seed`\n  \
samples = 8\n  \
seed = 1\n  \
learning_rate = { log_uniform = [1e-4, 3e-3] }   # also uniform, int_uniform, choice = [...]";

/// The command line of `sweep`. (Its doc comments are its `--help`, where `[fixed]` names a
/// TOML table, not a link.)
#[allow(rustdoc::broken_intra_doc_links)]
#[derive(Debug, Parser)]
#[command(name = "sweep", version, about = "Hyperparameter search over real proxima runs (grid or random, several seeds, resumable).", long_about = LONG_ABOUT, after_help = AFTER_HELP)]
pub struct SweepArgs {
    /// TOML specification of the sweep: seeds, out, preset, actors, parallel, config, [fixed], [grid], [random] (see below); flags override it
    #[arg(long, value_name = "FILE")]
    pub file: Option<PathBuf>,
    /// Grid values of one hyperparameter (repeat the flag for more; every combination runs)
    #[arg(long, value_name = "NAME=V1,V2,...")]
    pub grid: Vec<String>,
    /// Random distribution of one hyperparameter, DIST one of uniform:LO:HI, log_uniform:LO:HI, int_uniform:LO:HI, choice:A,B,... (repeat the flag for more)
    #[arg(long, value_name = "NAME=DIST")]
    pub random: Vec<String>,
    /// Random draws per grid point (needed with --random)
    #[arg(long, value_name = "N")]
    pub samples: Option<u32>,
    /// Seed of the random sampler: the same seed draws the same configurations [default: 0]
    #[arg(long, value_name = "S")]
    pub sampler_seed: Option<u64>,
    /// Seeds: each configuration runs once per seed (launch --seed), e.g. 1-3, 1,2,5 or 1-3,7 [default: 1]
    #[arg(long, value_name = "LIST")]
    pub seeds: Option<String>,
    /// Output folder (results, plots, every run's directory); the same folder again resumes the sweep
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Members run at once [default: max(1, available cores / (actors + 1))]
    #[arg(long, value_name = "N")]
    pub parallel: Option<usize>,
    /// Actor processes of each member (launch --actors) [default: 2]
    #[arg(long, value_name = "N")]
    pub actors: Option<u32>,
    /// Preset of every member: fast or seed (launch --preset) [default: fast]
    #[arg(long)]
    pub preset: Option<Preset>,
    /// TOML file of hyperparameters for every member, over the preset (its values are recorded in sweep.toml; swept names override it)
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The launch binary [default: launch next to the sweep binary]
    #[arg(long, value_name = "PATH")]
    pub launch: Option<PathBuf>,
    /// Continue interrupted members from their last checkpoint (launch --resume) instead of rerunning them from scratch
    #[arg(long)]
    pub resume_interrupted: bool,
    /// Print the members and their launch commands, then exit; runs and writes nothing
    #[arg(long)]
    pub dry_run: bool,
    /// The same value for every member (any hyperparameter flag of launch)
    #[command(flatten)]
    pub fixed: PpoOverrides,
}

/// What a sweep is, resolved: the part of the input that decides its members and their
/// runs. `sweep.toml` holds it; a restart in the same folder must resolve to an equal one.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSpec {
    pub preset: Preset,
    pub actors: u32,
    pub seeds: Vec<u64>,
    /// Hyperparameter → value, the same for every member (from --config, `[fixed]` and flags).
    pub fixed: BTreeMap<String, Value>,
    pub space: Space,
    /// `space.configurations()`.
    pub configurations: Vec<Configuration>,
}

/// The resolved command line: the spec and how to run it.
#[derive(Debug, Clone)]
pub struct Plan {
    pub spec: SweepSpec,
    pub out: PathBuf,
    /// `None`: the default for the machine.
    pub parallel: Option<usize>,
    pub launch: Option<PathBuf>,
    pub resume_interrupted: bool,
    pub dry_run: bool,
}

/// A TOML scalar: grid and fixed values may be written as numbers, booleans or strings.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum Scalar {
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
}

impl Scalar {
    fn text(&self) -> Value {
        match self {
            Self::Bool(b) => b.to_string(),
            Self::Int(i) => i.to_string(),
            Self::Float(f) => space::format_f64(*f),
            Self::Str(s) => s.clone(),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum SeedsField {
    List(Vec<u64>),
    Text(String),
}

/// The `--file` format (and `sweep.toml`'s).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    out: Option<PathBuf>,
    seeds: Option<SeedsField>,
    preset: Option<String>,
    actors: Option<u32>,
    parallel: Option<usize>,
    config: Option<PathBuf>,
    #[serde(default)]
    fixed: BTreeMap<String, Scalar>,
    #[serde(default)]
    grid: BTreeMap<String, Vec<Scalar>>,
    #[serde(default)]
    random: toml::Table,
    /// Written into sweep.toml; when present in a --file, it must match the resolution.
    configurations: Option<Vec<toml::Table>>,
}

/// Parses every hyperparameter flag of `launch` (the configuration's own clap arguments).
#[derive(Debug, Parser)]
#[command(no_binary_name = true)]
struct Probe {
    #[command(flatten)]
    overrides: PpoOverrides,
}

/// The hyperparameter names (the configuration's field names), in declaration order.
pub fn hyperparameter_names() -> Vec<String> {
    Probe::command()
        .get_arguments()
        .filter(|a| a.get_long().is_some())
        .map(|a| a.get_id().as_str().to_string())
        .filter(|id| id != "help" && id != "version")
        .collect()
}

/// `learning-rate` → `learning_rate`.
fn normalise(name: &str) -> String {
    name.trim().replace('-', "_")
}

fn flag_name(name: &str) -> String {
    format!("--{}", name.replace('_', "-"))
}

/// The launch flags that set `values` (`--name=value`: a value may start with '-').
pub fn flags(values: &BTreeMap<String, Value>) -> Vec<String> {
    values
        .iter()
        .map(|(k, v)| format!("{}={v}", flag_name(k)))
        .collect()
}

/// Parses `values` with launch's own flag parser; the error is one line.
pub fn to_overrides(values: &BTreeMap<String, Value>) -> Result<PpoOverrides, String> {
    Probe::try_parse_from(flags(values))
        .map(|p| p.overrides)
        .map_err(|e| {
            let text = e.to_string();
            let first = text.lines().next().unwrap_or("").trim();
            first.strip_prefix("error: ").unwrap_or(first).to_string()
        })
}

/// A clap error in one line: its first line and its tips, then where the flags are listed.
pub fn one_line_clap_error(e: &clap::Error) -> String {
    let text = e.to_string();
    let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
    let mut parts: Vec<String> = lines.next().map(String::from).into_iter().collect();
    parts.extend(lines.filter(|l| l.starts_with("tip:")).map(String::from));
    format!("{} (sweep --help lists the flags)", parts.join("; "))
}

/// The fields an overrides value sets, as launch-flag text.
fn overrides_to_values(o: &PpoOverrides) -> BTreeMap<String, Value> {
    let mut out = BTreeMap::new();
    if let Ok(serde_json::Value::Object(map)) = serde_json::to_value(o) {
        for (k, v) in map {
            let text = match v {
                serde_json::Value::Null => continue,
                serde_json::Value::String(s) => s,
                serde_json::Value::Number(n) => match n.as_f64() {
                    Some(f) if n.is_f64() => space::format_f64(f),
                    _ => n.to_string(),
                },
                other => other.to_string(),
            };
            out.insert(k, text);
        }
    }
    out
}

/// Levenshtein distance, for "did you mean".
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != *cb))
                .min(prev[j + 1] + 1)
                .min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

fn check_name(name: &str, known: &[String], role: &str) -> Result<(), String> {
    if name == "seed" {
        return Err(format!(
            "{role} seed: the seed of each member is set by --seeds (seeds = ... in a --file)"
        ));
    }
    if known.iter().any(|k| k == name) {
        return Ok(());
    }
    let best = known
        .iter()
        .map(|k| (edit_distance(name, k), k))
        .min()
        .filter(|(d, _)| *d <= 3);
    let hint = match best {
        Some((_, k)) => format!("did you mean {k}?"),
        None => "launch --help lists them (Hyperparameters)".into(),
    };
    Err(format!("{role} {name}: not a hyperparameter; {hint}"))
}

fn parse_named<'a>(text: &'a str, flag: &str) -> Result<(String, &'a str), String> {
    let (name, rest) = text
        .split_once('=')
        .ok_or_else(|| format!("{flag} '{text}' is not NAME=..."))?;
    Ok((normalise(name), rest))
}

impl SweepFile {
    fn read(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        toml::from_str(&text).map_err(|e| {
            format!(
                "{}: {}",
                path.display(),
                e.to_string().trim().replace('\n', " ")
            )
        })
    }

    /// [random]'s `samples`, `seed` and distributions.
    fn random_parts(&self) -> Result<RandomTable, String> {
        let mut samples = None;
        let mut seed = None;
        let mut dists = BTreeMap::new();
        for (k, v) in &self.random {
            match k.as_str() {
                "samples" => {
                    samples = Some(
                        v.as_integer()
                            .and_then(|i| u32::try_from(i).ok())
                            .ok_or_else(|| format!("[random] samples = {v} is not a count"))?,
                    )
                }
                "seed" => {
                    seed = Some(
                        v.as_integer()
                            .and_then(|i| u64::try_from(i).ok())
                            .ok_or_else(|| {
                                format!("[random] seed = {v} is not a non-negative integer")
                            })?,
                    )
                }
                name => {
                    let d: Distribution = v.clone().try_into().map_err(|e: toml::de::Error| {
                        format!(
                            "[random] {name}: {} (write {{ uniform = [LO, HI] }}, {{ log_uniform = [LO, HI] }}, {{ int_uniform = [LO, HI] }} or {{ choice = [A, B] }})",
                            e.message().trim()
                        )
                    })?;
                    // Choice values may be written as numbers or booleans too.
                    dists.insert(normalise(name), d);
                }
            }
        }
        Ok(RandomTable {
            samples,
            seed,
            dists,
        })
    }
}

/// A --file's [random] table, taken apart.
struct RandomTable {
    samples: Option<u32>,
    seed: Option<u64>,
    dists: BTreeMap<String, Distribution>,
}

/// Reads a choice list written with any TOML scalars (the derived form wants strings).
fn normalise_choices(random: &toml::Table) -> toml::Table {
    let mut out = random.clone();
    for (_, v) in out.iter_mut() {
        if let Some(t) = v.as_table_mut() {
            if let Some(toml::Value::Array(items)) = t.get_mut("choice") {
                for item in items.iter_mut() {
                    if !item.is_str() {
                        let text = match &*item {
                            toml::Value::Float(f) => space::format_f64(*f),
                            other => other.to_string(),
                        };
                        *item = toml::Value::String(text);
                    }
                }
            }
        }
    }
    out
}

/// Resolves the command line (and its --file) into a [`Plan`]; the error is one line.
pub fn resolve(args: &SweepArgs) -> Result<Plan, String> {
    let mut file = match &args.file {
        Some(p) => SweepFile::read(p)?,
        None => SweepFile::default(),
    };
    file.random = normalise_choices(&file.random);
    let base = args
        .file
        .as_deref()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let in_file = |p: &Path| {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            base.join(p)
        }
    };
    let known = hyperparameter_names();

    let seeds = match (&args.seeds, &file.seeds) {
        (Some(s), _) => space::parse_seeds(s)?,
        (None, Some(SeedsField::Text(s))) => space::parse_seeds(s)?,
        (None, Some(SeedsField::List(v))) => {
            space::check_seeds(v).map_err(|e| format!("seeds: {e}"))?;
            v.clone()
        }
        (None, None) => vec![1],
    };
    let preset = match (&args.preset, &file.preset) {
        (Some(p), _) => *p,
        (None, Some(s)) => s.parse::<Preset>().map_err(|e| format!("preset: {e}"))?,
        (None, None) => Preset::Fast,
    };
    let actors = args.actors.or(file.actors).unwrap_or(2);
    if actors == 0 || actors > MAX_ACTORS {
        return Err(format!(
            "--actors must be in 1..={MAX_ACTORS}, got {actors}"
        ));
    }
    let parallel = args.parallel.or(file.parallel);
    if parallel == Some(0) {
        return Err("--parallel must be at least 1".into());
    }
    let out = match (&args.out, &file.out) {
        (Some(o), _) => o.clone(),
        (None, Some(o)) => in_file(o),
        (None, None) => return Err("--out DIR is required (or out = \"DIR\" in the --file)".into()),
    };

    // The command line's roles: a name given twice there is ambiguous.
    let mut cli_grid: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    for g in &args.grid {
        let (name, rest) = parse_named(g, "--grid")?;
        if cli_grid
            .insert(name.clone(), space::split_list(rest))
            .is_some()
        {
            return Err(format!("--grid {name} is given twice"));
        }
    }
    let mut cli_random: BTreeMap<String, Distribution> = BTreeMap::new();
    for r in &args.random {
        let (name, rest) = parse_named(r, "--random")?;
        let d = Distribution::parse_flag(rest).map_err(|e| format!("--random {name}: {e}"))?;
        if cli_random.insert(name.clone(), d).is_some() {
            return Err(format!("--random {name} is given twice"));
        }
    }
    let cli_fixed = overrides_to_values(&args.fixed);
    for name in cli_grid.keys() {
        if cli_random.contains_key(name) {
            return Err(format!("{name} is given to both --grid and --random"));
        }
        if cli_fixed.contains_key(name) {
            return Err(format!(
                "{name} is both swept (--grid) and fixed ({})",
                flag_name(name)
            ));
        }
    }
    for name in cli_random.keys() {
        if cli_fixed.contains_key(name) {
            return Err(format!(
                "{name} is both swept (--random) and fixed ({})",
                flag_name(name)
            ));
        }
    }
    let cli_names: std::collections::BTreeSet<String> = cli_grid
        .keys()
        .chain(cli_random.keys())
        .chain(cli_fixed.keys())
        .cloned()
        .collect();
    let on_cli = |n: &str| cli_names.contains(n);

    // The file's roles, less what the command line replaces.
    let RandomTable {
        samples: file_samples,
        seed: file_sampler_seed,
        dists: file_random,
    } = file.random_parts()?;
    let mut file_fixed: BTreeMap<String, Value> = BTreeMap::new();
    for (k, v) in &file.fixed {
        file_fixed.insert(normalise(k), v.text());
    }
    let mut file_grid: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    for (k, v) in &file.grid {
        file_grid.insert(normalise(k), v.iter().map(Scalar::text).collect());
    }
    for name in file_grid.keys() {
        if file_random.contains_key(name) || file_fixed.contains_key(name) {
            return Err(format!(
                "{name} is in more than one of [fixed], [grid] and [random]"
            ));
        }
    }
    for name in file_random.keys() {
        if file_fixed.contains_key(name) {
            return Err(format!("{name} is in both [fixed] and [random]"));
        }
    }
    let mut grid: BTreeMap<String, Vec<Value>> =
        file_grid.into_iter().filter(|(k, _)| !on_cli(k)).collect();
    grid.extend(cli_grid);
    let mut random: BTreeMap<String, Distribution> = file_random
        .into_iter()
        .filter(|(k, _)| !on_cli(k))
        .collect();
    random.extend(cli_random);

    // Fixed: the --config file, then [fixed], then the flags; swept names override them.
    let mut fixed: BTreeMap<String, Value> = BTreeMap::new();
    let config = args
        .config
        .clone()
        .or_else(|| file.config.as_deref().map(in_file));
    if let Some(path) = &config {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read config file {}: {e}", path.display()))?;
        let o = proxima_config::PpoConfig::overrides_from_toml(&text).map_err(|e| {
            format!(
                "config file {}: {}",
                path.display(),
                e.trim().replace('\n', " ")
            )
        })?;
        let mut values = overrides_to_values(&o);
        // Each member's seed comes from --seeds.
        values.remove("seed");
        fixed.extend(values);
    }
    fixed.extend(file_fixed.into_iter().filter(|(k, _)| !on_cli(k)));
    fixed.extend(cli_fixed);
    for name in fixed.keys() {
        check_name(name, &known, "fixed")?;
    }
    for name in grid.keys() {
        check_name(name, &known, "grid")?;
    }
    for name in random.keys() {
        check_name(name, &known, "random")?;
    }
    fixed.retain(|k, _| !grid.contains_key(k) && !random.contains_key(k));

    let has_random = !random.is_empty();
    let space = Space {
        grid,
        random,
        samples: if has_random {
            args.samples.or(file_samples).unwrap_or(0)
        } else {
            args.samples.or(file_samples).unwrap_or(1)
        },
        sampler_seed: if has_random {
            args.sampler_seed.or(file_sampler_seed).unwrap_or(0)
        } else {
            0
        },
    };
    space.check()?;
    let configurations = space.configurations();
    let spec = SweepSpec {
        preset,
        actors,
        seeds,
        fixed,
        space,
        configurations,
    };
    spec.validate()?;
    if let Some(listed) = &file.configurations {
        let listed = parse_configurations(listed)?;
        if listed != spec.configurations {
            return Err(format!(
                "{}: its [[configurations]] are not what its [grid] and [random] give (remove them, or the flags that change the space)",
                args.file.as_deref().unwrap_or(Path::new("--file")).display()
            ));
        }
    }
    Ok(Plan {
        spec,
        out,
        parallel,
        launch: args.launch.clone(),
        resume_interrupted: args.resume_interrupted,
        dry_run: args.dry_run,
    })
}

fn parse_configurations(tables: &[toml::Table]) -> Result<Vec<Configuration>, String> {
    tables
        .iter()
        .map(|t| {
            let mut values = BTreeMap::new();
            let mut id = None;
            for (k, v) in t {
                let text = v
                    .as_str()
                    .ok_or_else(|| format!("[[configurations]] {k} = {v}: values are strings"))?
                    .to_string();
                if k == "id" {
                    id = Some(text);
                } else {
                    values.insert(k.clone(), text);
                }
            }
            Ok(Configuration {
                id: id.ok_or("[[configurations]] without an id")?,
                values,
            })
        })
        .collect()
}

impl SweepSpec {
    /// The hyperparameter values of one member: fixed, the configuration's, its seed.
    pub fn member_values(&self, config: &Configuration, seed: u64) -> BTreeMap<String, Value> {
        let mut v = self.fixed.clone();
        v.extend(config.values.clone());
        v.insert("seed".into(), seed.to_string());
        v
    }

    /// Every configuration through launch's flag parser and configuration checks.
    pub fn validate(&self) -> Result<(), String> {
        for c in &self.configurations {
            let values = self.member_values(c, self.seeds[0]);
            let what = || {
                if c.values.is_empty() {
                    "the configuration".to_string()
                } else {
                    let kv: Vec<String> =
                        c.values.iter().map(|(k, v)| format!("{k}={v}")).collect();
                    format!("configuration {} ({})", c.id, kv.join(" "))
                }
            };
            let o = to_overrides(&values).map_err(|e| format!("{}: {e}", what()))?;
            proxima_config::effective_config(self.preset, None, &o)
                .map_err(|e| format!("{}: {e}", what()))?;
        }
        Ok(())
    }

    /// The swept hyperparameters (grid, then random names).
    pub fn parameters(&self) -> Vec<String> {
        self.space.parameters()
    }

    /// `sweep.toml`: this spec as a TOML file that `sweep --file` also reads.
    pub fn to_toml(&self) -> String {
        let s = |v: &str| toml::Value::String(v.to_string()).to_string();
        let mut out = String::new();
        out +=
            "# The resolved specification of this sweep, written by `sweep`. Running sweep again\n";
        out += "# with this folder as --out resumes it only if its input resolves to this same\n";
        out += "# specification. `sweep --file` reads this file too.\n";
        out += &format!("preset = {}\n", s(&self.preset.to_string()));
        out += &format!("actors = {}\n", self.actors);
        let seeds: Vec<String> = self.seeds.iter().map(u64::to_string).collect();
        out += &format!("seeds = [{}]\n", seeds.join(", "));
        out += "\n[fixed]\n";
        for (k, v) in &self.fixed {
            out += &format!("{k} = {}\n", s(v));
        }
        out += "\n[grid]\n";
        for (k, vs) in &self.space.grid {
            let items: Vec<String> = vs.iter().map(|v| s(v)).collect();
            out += &format!("{k} = [{}]\n", items.join(", "));
        }
        if !self.space.random.is_empty() {
            out += "\n[random]\n";
            out += &format!("samples = {}\n", self.space.samples);
            out += &format!("seed = {}\n", self.space.sampler_seed);
            for (k, d) in &self.space.random {
                let v = toml::Value::try_from(d).expect("a distribution is a TOML table");
                out += &format!("{k} = {v}\n");
            }
        }
        for c in &self.configurations {
            out += "\n[[configurations]]\n";
            out += &format!("id = {}\n", s(&c.id));
            for (k, v) in &c.values {
                out += &format!("{k} = {}\n", s(v));
            }
        }
        out
    }

    /// Reads a `sweep.toml` back (as a --file with no flags).
    pub fn from_file(path: &Path) -> Result<Self, String> {
        let file = std::ffi::OsString::from(path.as_os_str());
        let args = SweepArgs::try_parse_from([
            "sweep".into(),
            "--file".into(),
            file,
            "--out".into(),
            std::ffi::OsString::from("."),
        ])
        .map_err(|e| e.to_string())?;
        resolve(&args).map(|p| p.spec)
    }

    /// The first part in which `self` and `other` differ, in words; `None` when equal.
    pub fn difference(&self, other: &Self) -> Option<String> {
        fn show<T: std::fmt::Debug>(v: &T) -> String {
            format!("{v:?}")
        }
        let parts: [(&str, String, String); 7] = [
            ("preset", self.preset.to_string(), other.preset.to_string()),
            ("actors", self.actors.to_string(), other.actors.to_string()),
            ("seeds", show(&self.seeds), show(&other.seeds)),
            (
                "fixed hyperparameters",
                show(&self.fixed),
                show(&other.fixed),
            ),
            ("grid", show(&self.space.grid), show(&other.space.grid)),
            (
                "random",
                show(&(
                    &self.space.random,
                    self.space.samples,
                    self.space.sampler_seed,
                )),
                show(&(
                    &other.space.random,
                    other.space.samples,
                    other.space.sampler_seed,
                )),
            ),
            (
                "configurations",
                show(&self.configurations),
                show(&other.configurations),
            ),
        ];
        parts
            .into_iter()
            .find(|(_, a, b)| a != b)
            .map(|(what, a, b)| format!("{what}: {a} there, {b} here"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(list: &[&str]) -> SweepArgs {
        SweepArgs::try_parse_from(std::iter::once("sweep").chain(list.iter().copied())).unwrap()
    }

    fn temp(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("proxima-sweep-spec-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn names_are_the_configuration_fields() {
        let names = hyperparameter_names();
        for n in [
            "learning_rate",
            "batch_size",
            "env_id",
            "seed",
            "max_env_steps",
        ] {
            assert!(names.iter().any(|k| k == n), "{n} in {names:?}");
        }
        assert!(!names.iter().any(|k| k == "help"));
    }

    #[test]
    fn flags_resolve_to_a_grid() {
        let p = resolve(&args(&[
            "--grid",
            "learning_rate=0.0005,0.001",
            "--grid",
            "batch-size=64,128",
            "--seeds",
            "1-3",
            "--env-id",
            "CartPole-v1",
            "--out",
            "x",
        ]))
        .unwrap();
        assert_eq!(p.spec.configurations.len(), 4);
        assert_eq!(p.spec.seeds, [1, 2, 3]);
        assert_eq!(p.spec.fixed["env_id"], "CartPole-v1");
        assert_eq!(p.spec.parameters(), ["batch_size", "learning_rate"]);
        let v = p.spec.member_values(&p.spec.configurations[3], 2);
        assert_eq!(
            flags(&v),
            [
                "--batch-size=128",
                "--env-id=CartPole-v1",
                "--learning-rate=0.001",
                "--seed=2"
            ]
        );
    }

    #[test]
    fn bad_names_and_values_are_one_line_errors() {
        let cases: &[(&[&str], &str)] = &[
            (
                &["--grid", "learnin_rate=0.1"],
                "did you mean learning_rate",
            ),
            (&["--grid", "learning_rate=abc"], "learning-rate"),
            (
                &["--grid", "learning_rate=0.001,-1"],
                "learning_rate must be in (0, 1)",
            ),
            (&["--grid", "batch_size=4096"], "batch_size"),
            (&["--grid", "activation=relu,sigmoid"], "sigmoid"),
            (&["--grid", "seed=1,2"], "--seeds"),
            (&["--seed", "3"], "--seeds"),
            (&["--grid", "epsilon=0.1", "--epsilon", "0.2"], "both swept"),
            (
                &[
                    "--random",
                    "learning_rate=log_uniform:0:1",
                    "--samples",
                    "2",
                ],
                "0 < lo",
            ),
            (
                &["--random", "learning_rate=log_uniform:1e-4:1e-3"],
                "samples",
            ),
            (&["--seeds", "3-1"], "empty"),
            (&["--env-id", "Nope-v0"], "env_id"),
            (&["--actors", "0"], "--actors"),
        ];
        for (list, expect) in cases {
            let mut a: Vec<&str> = list.to_vec();
            a.extend(["--out", "x"]);
            let e = resolve(&args(&a)).unwrap_err();
            assert!(e.contains(expect), "{list:?}: expected '{expect}' in '{e}'");
            assert!(!e.contains('\n'), "one line: {e}");
        }
        let e = resolve(&args(&["--grid", "learning_rate=0.001"])).unwrap_err();
        assert!(e.contains("--out"), "{e}");
    }

    #[test]
    fn a_file_resolves_and_flags_override_it() {
        let dir = temp("file");
        std::fs::write(
            dir.join("base.toml"),
            "max_env_steps = 50000\nlearning_rate = 0.002\nseed = 9\n",
        )
        .unwrap();
        std::fs::write(
            dir.join("sweep.toml"),
            r#"
out = "sweeps/lr"
seeds = "1-2"
config = "base.toml"
[fixed]
env_id = "CartPole-v1"
[grid]
batch_size = [64, 128]
[random]
samples = 3
seed = 5
learning_rate = { log_uniform = [1e-4, 3e-3] }
activation = { choice = ["tanh", "relu"] }
"#,
        )
        .unwrap();
        let file = dir.join("sweep.toml");
        let p = resolve(&args(&["--file", file.to_str().unwrap()])).unwrap();
        assert_eq!(p.out, dir.join("sweeps/lr"));
        assert_eq!(p.spec.seeds, [1, 2]);
        assert_eq!(p.spec.configurations.len(), 6);
        // The config file's values are fixed, less the swept names and the seed.
        assert_eq!(
            p.spec.fixed.get("max_env_steps").map(String::as_str),
            Some("50000")
        );
        assert!(!p.spec.fixed.contains_key("learning_rate"));
        assert!(!p.spec.fixed.contains_key("seed"));
        assert_eq!(
            p.spec.parameters(),
            ["batch_size", "activation", "learning_rate"]
        );
        // Flags override the file: a grid flag replaces the file's random entry.
        let q = resolve(&args(&[
            "--file",
            file.to_str().unwrap(),
            "--grid",
            "learning_rate=0.001",
            "--seeds",
            "4",
        ]))
        .unwrap();
        assert_eq!(q.spec.seeds, [4]);
        assert_eq!(q.spec.space.grid["learning_rate"], ["0.001"]);
        assert!(!q.spec.space.random.contains_key("learning_rate"));
        assert_eq!(q.spec.configurations.len(), 2 * 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn sweep_toml_reads_back_to_the_same_spec() {
        let dir = temp("roundtrip");
        let p = resolve(&args(&[
            "--grid",
            "batch_size=64,128",
            "--random",
            "learning_rate=log_uniform:1e-4:3e-3",
            "--random",
            "activation=choice:tanh,relu",
            "--samples",
            "3",
            "--sampler-seed",
            "11",
            "--seeds",
            "1,5",
            "--max-env-steps",
            "20000",
            "--preset",
            "fast",
            "--actors",
            "1",
            "--out",
            "x",
        ]))
        .unwrap();
        let path = dir.join("sweep.toml");
        std::fs::write(&path, p.spec.to_toml()).unwrap();
        let back = SweepSpec::from_file(&path).unwrap();
        assert_eq!(back, p.spec, "{}", p.spec.to_toml());
        assert_eq!(back.difference(&p.spec), None);
        let mut other = p.spec.clone();
        other.seeds = vec![1, 2];
        assert!(back.difference(&other).unwrap().starts_with("seeds"));
        // An edited [[configurations]] list no longer matches its space.
        let text = p.spec.to_toml().replacen("id = \"c0\"", "id = \"c9\"", 1);
        std::fs::write(&path, text).unwrap();
        let e = SweepSpec::from_file(&path).unwrap_err();
        assert!(e.contains("configurations"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn file_errors_name_the_problem() {
        let dir = temp("bad");
        let cases = [
            (
                "[grid]\nlearning_rate = [0.1]\n[fixed]\nlearning_rate = 0.2\n",
                "more than one",
            ),
            (
                "[random]\nsamples = 2\nlearning_rate = { normal = [0, 1] }\n",
                "log_uniform",
            ),
            ("colour = 1\n", "colour"),
            (
                "[fixed]\nhidden_dimension = 32\n",
                "did you mean hidden_dimensions",
            ),
        ];
        for (text, expect) in cases {
            let path = dir.join("s.toml");
            std::fs::write(&path, text).unwrap();
            let e = resolve(&args(&["--file", path.to_str().unwrap(), "--out", "x"])).unwrap_err();
            assert!(e.contains(expect), "{text}: expected '{expect}' in '{e}'");
            assert!(!e.contains('\n'), "one line: {e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
