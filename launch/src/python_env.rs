//! A run on an environment only Python has (a MuJoCo task, a user's own `gymnasium.Env`):
//! the Python that steps it, its description from `python -m proxima_actor.describe` (what
//! the learner builds the run spec and validation bounds from), and the evaluator process
//! that plays the learner's greedy evaluations.

use proxima_config::EnvDescription;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The Python of `scripts/python-actor-env`, relative to the directory launch runs in.
pub const DEFAULT_PYTHON: &str = "python/.venv/bin/python";

/// The Python to use: `--python`, else [`DEFAULT_PYTHON`]; an error says how to make it.
pub fn python_for(flag: Option<&Path>, env_id: &str) -> Result<PathBuf, String> {
    let python = flag.map_or_else(|| PathBuf::from(DEFAULT_PYTHON), Path::to_path_buf);
    if python.is_file() {
        return Ok(python);
    }
    Err(format!(
        "env_id '{env_id}' is not one of proxima's own environments ({}), so Python actors \
         step it, and {} does not exist: make it with scripts/python-actor-env (in the \
         repository's root), or give --python PATH (a Python with proxima_actor installed)",
        proxima_envs::known_envs().join(", "),
        python.display()
    ))
}

/// Runs `python -m proxima_actor.describe ENV` and parses what it prints; the error is one
/// line (describe's own message when Python cannot make the environment).
pub fn describe_env(
    python: &Path,
    env_id: &str,
    max_episode_steps: Option<u32>,
) -> Result<(EnvDescription, String), String> {
    let mut cmd = Command::new(python);
    cmd.args(["-m", "proxima_actor.describe", env_id]);
    if let Some(n) = max_episode_steps {
        cmd.arg("--max-episode-steps").arg(n.to_string());
    }
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run {}: {e}", python.display()))?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let last = stderr.trim().lines().last().unwrap_or("").trim();
        let last = last.strip_prefix("describe: error: ").unwrap_or(last);
        let hint = if last.contains("ModuleNotFoundError") {
            " (a module of your own: put its folder on PYTHONPATH)"
        } else {
            ""
        };
        return Err(format!(
            "env_id '{env_id}' is neither one of proxima's own environments ({}) nor one \
             Python can make: {last}{hint}",
            proxima_envs::known_envs().join(", ")
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let d = EnvDescription::from_json(&text)?;
    Ok((d, text))
}

/// The last line a child wrote to stderr, kept while every line is passed on to launch's
/// own stderr (so a failing actor's last word, e.g. the last line of a Python traceback,
/// can go into launch's message about it).
#[derive(Clone, Default)]
pub struct LastLine(
    std::sync::Arc<std::sync::Mutex<String>>,
    std::sync::Arc<std::sync::atomic::AtomicBool>,
);

impl LastLine {
    /// Passes `stderr` through on a thread of its own, remembering its last non-empty line.
    pub fn follow(stderr: std::process::ChildStderr) -> Self {
        use std::io::{BufRead, Write};
        let last = LastLine::default();
        let keep = last.clone();
        let _ = std::thread::Builder::new()
            .name("child-stderr".into())
            .spawn(move || {
                let reader = std::io::BufReader::new(stderr);
                for line in reader.split(b'\n').map_while(Result::ok) {
                    let text = String::from_utf8_lossy(&line).into_owned();
                    let mut err = std::io::stderr().lock();
                    let _ = err.write_all(&line);
                    let _ = err.write_all(b"\n");
                    if !text.trim().is_empty() {
                        if let Ok(mut l) = keep.0.lock() {
                            *l = text.trim().to_string();
                        }
                    }
                }
                keep.1.store(true, std::sync::atomic::Ordering::Release);
            });
        last
    }

    /// The last line, once the child's stderr has ended (waits at most `timeout` for that:
    /// the child has exited, but its last lines may still be in the pipe).
    pub fn last(&self, timeout: std::time::Duration) -> String {
        let start = std::time::Instant::now();
        while !self.1.load(std::sync::atomic::Ordering::Acquire) && start.elapsed() < timeout {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        self.get()
    }

    /// The last line so far ("" when none).
    pub fn get(&self) -> String {
        self.0.lock().map(|l| l.clone()).unwrap_or_default()
    }
}
