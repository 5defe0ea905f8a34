//! The events files read back by the real TensorBoard: `read_tensorboard.py` loads each
//! folder with `tensorboard.backend.event_processing.event_accumulator.EventAccumulator`
//! (what `tensorboard --logdir` uses) and prints the scalars it finds; they must be exactly
//! those written (tags, steps, float32 values and float64 wall times, bit for bit), for a
//! folder of one file, a resumed run (two files, no step twice), a run that crashed in the
//! middle of a record and was resumed, and a run rolled back to a checkpoint and resumed.
//!
//! The Python is `$PROXIMA_PYTHON`, else `<repo>/.venv/bin/python` (made by
//! `scripts/pytorch-env`, which installs `tensorboard`). Without either the test fails and
//! says how to make one.

use proxima_tensorboard::{
    last_step, read_events, truncate_after, EventWriter, ReadProblem, ScalarEvent,
};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A fresh folder under the system's temporary folder, removed on drop.
struct TestDir(PathBuf);

impl TestDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!(
            "proxima-tensorboard-it-{name}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The Python to read with: `$PROXIMA_PYTHON`, else the project's `.venv`.
fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("PROXIMA_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = repo_root().join(".venv/bin/python");
    if venv.exists() {
        return venv;
    }
    panic!(
        "this test reads the events files back with the `tensorboard` Python package, and \
         finds no Python for it: PROXIMA_PYTHON is not set and {} does not exist.\n\
         Either create the project's environment, which includes tensorboard:\n    \
         scripts/pytorch-env -c pass    (the first time it downloads ~3 GB of PyTorch/CUDA wheels)\n\
         or make a small one and point PROXIMA_PYTHON at it:\n    \
         python3 -m venv /tmp/tbvenv && /tmp/tbvenv/bin/pip install tensorboard\n    \
         PROXIMA_PYTHON=/tmp/tbvenv/bin/python cargo test --release -p proxima-tensorboard",
        venv.display()
    )
}

/// Per folder, per tag: (step, wall time bits, value bits), as TensorBoard reads them.
type Seen = BTreeMap<String, Vec<(i64, u64, u32)>>;

fn read_with_tensorboard(dirs: &[&Path]) -> (Vec<Seen>, Vec<f64>) {
    let py = python();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_tensorboard.py");
    let out = Command::new(&py)
        .arg(&script)
        .args(dirs)
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "cannot run {} (from PROXIMA_PYTHON or .venv): {e}",
                py.display()
            )
        });
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{} {} failed ({}):\n{stderr}{}",
        py.display(),
        script.display(),
        out.status,
        if stderr.contains("cannot import tensorboard") {
            "\nThis Python lacks the tensorboard package. For the project's .venv run \
             `scripts/pytorch-env -c pass` (it adds tensorboard to an existing .venv without \
             reinstalling the rest); for another one, `<python> -m pip install tensorboard`."
        } else {
            ""
        }
    );
    let json: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "read_tensorboard.py printed no JSON ({e}):\n{}",
            String::from_utf8_lossy(&out.stdout)
        )
    });
    let mut seen = Vec::new();
    let mut versions = Vec::new();
    for dir in dirs {
        let d = &json[dir.to_str().unwrap()];
        versions.push(d["file_version"].as_f64().unwrap_or(f64::NAN));
        let mut by_tag = Seen::new();
        for (tag, points) in d["scalars"].as_object().expect("scalars") {
            let points = points
                .as_array()
                .unwrap()
                .iter()
                .map(|p| {
                    (
                        p[0].as_i64().unwrap(),
                        p[1].as_u64().unwrap(),
                        p[2].as_u64().unwrap() as u32,
                    )
                })
                .collect();
            by_tag.insert(tag.clone(), points);
        }
        let tags: Vec<&str> = d["tags"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_str().unwrap())
            .collect();
        assert_eq!(tags, by_tag.keys().map(String::as_str).collect::<Vec<_>>());
        seen.push(by_tag);
    }
    (seen, versions)
}

fn by_tag(scalars: &[ScalarEvent]) -> Seen {
    let mut m = Seen::new();
    for s in scalars {
        m.entry(s.tag.clone()).or_default().push((
            s.step,
            s.wall_time.to_bits(),
            s.value.to_bits(),
        ));
    }
    m
}

/// What this crate's own reader finds in `dir`, all files in order.
fn read_with_rust(dir: &Path) -> Seen {
    let all: Vec<ScalarEvent> = read_events(dir)
        .unwrap()
        .into_iter()
        .flat_map(|f| f.scalars)
        .collect();
    by_tag(&all)
}

#[test]
fn tensorboard_reads_back_exactly_what_was_written() {
    // 1. One file: several tags, special values, steps from negative to 2^40, both APIs.
    let single = TestDir::new("single");
    let mut expected_single = Vec::new();
    {
        let mut w = EventWriter::create(&single.0).unwrap();
        let specials = [
            0.0f32,
            -0.0,
            1.0 / 3.0,
            -2.5e-40, // subnormal
            f32::MAX,
            f32::MIN_POSITIVE,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            123_456.79,
        ];
        for (i, &v) in specials.iter().enumerate() {
            let step = [-5i64, 0, 1, 2, 1 << 20, 1 << 40, 7, 8, 9, 10][i];
            let wall = 1_765_000_000.0 + i as f64 / 3.0;
            w.add_scalar("special/value", step, v, wall).unwrap();
            expected_single.push(("special/value", step, wall, v));
        }
        for k in 1..=50i64 {
            let step = k * 2048;
            let wall = 1_765_000_100.0 + k as f64 * 0.015625;
            let row = [
                ("train/return_mean", 9.5 + k as f32 * 9.7),
                ("loss/policy", -0.01 / k as f32),
                ("loss/value", 100.0 / (k * k) as f32),
                ("ppo/approx_kl", 1e-4 * k as f32),
            ];
            assert!(w.add_scalars(step, wall, &row).unwrap());
            for (tag, v) in row {
                expected_single.push((tag, step, wall, v));
            }
        }
        w.close().unwrap();
    }

    // 2. A resumed run: steps 1..=5, then a new process's writer, which resumes after a
    // rollback to step 2 and redoes 3..=8 with other values; 3..=5 must not appear twice.
    let resumed = TestDir::new("resumed");
    let mut expected_resumed = Vec::new();
    {
        let mut w = EventWriter::resume(&resumed.0).unwrap();
        for step in 1..=5i64 {
            let (wall, v) = (1e9 + step as f64, step as f32 * 100.0);
            w.add_scalars(step, wall, &[("x", v)]).unwrap();
            expected_resumed.push(("x", step, wall, v));
        }
    } // dropped: flushed
    assert_eq!(last_step(&resumed.0).unwrap(), Some(5));
    {
        let mut w = EventWriter::resume(&resumed.0).unwrap();
        assert_eq!(w.skip_through(), Some(5));
        for step in 3..=8i64 {
            let (wall, v) = (2e9 + step as f64, -(step as f32));
            if w.add_scalars(step, wall, &[("x", v)]).unwrap() {
                expected_resumed.push(("x", step, wall, v));
            }
        }
    }
    assert_eq!(read_events(&resumed.0).unwrap().len(), 2);

    // 3. A crash in the middle of writing step 4's record, then a resume.
    let crashed = TestDir::new("crashed");
    let mut expected_crashed = Vec::new();
    {
        let mut w = EventWriter::create(&crashed.0).unwrap();
        for step in 1..=4i64 {
            let (wall, v) = (1.5e9 + step as f64, step as f32 + 0.5);
            w.add_scalars(step, wall, &[("a", v), ("b", -v)]).unwrap();
            if step < 4 {
                expected_crashed.push(("a", step, wall, v));
                expected_crashed.push(("b", step, wall, -v));
            }
        }
        let path = w.path().to_path_buf();
        w.close().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 9]).unwrap();
        let files = read_events(&crashed.0).unwrap();
        assert!(
            matches!(files[0].problems[..], [ReadProblem::Truncated { .. }]),
            "{:?}",
            files[0].problems
        );
    }
    {
        let mut w = EventWriter::resume(&crashed.0).unwrap();
        assert_eq!(w.skip_through(), Some(3), "the cut record does not count");
        for step in 4..=6i64 {
            let (wall, v) = (1.6e9 + step as f64, step as f32 * 10.0);
            assert!(w.add_scalars(step, wall, &[("a", v), ("b", -v)]).unwrap());
            expected_crashed.push(("a", step, wall, v));
            expected_crashed.push(("b", step, wall, -v));
        }
    }

    // 4. A run rolled back to its checkpoint at step 3 (truncate_after) and resumed: the
    // new values of 4..=6 replace the old ones.
    let rolled_back = TestDir::new("rolled_back");
    let mut expected_rolled_back = Vec::new();
    {
        let mut w = EventWriter::create(&rolled_back.0).unwrap();
        for step in 1..=6i64 {
            let (wall, v) = (1.7e9 + step as f64, step as f32);
            w.add_scalars(step, wall, &[("y", v)]).unwrap();
            if step <= 3 {
                expected_rolled_back.push(("y", step, wall, v));
            }
        }
    }
    assert_eq!(truncate_after(&rolled_back.0, 3).unwrap(), 3);
    {
        let mut w = EventWriter::resume(&rolled_back.0).unwrap();
        assert_eq!(w.skip_through(), Some(3));
        for step in 4..=6i64 {
            let (wall, v) = (1.8e9 + step as f64, step as f32 * -7.0);
            assert!(w.add_scalars(step, wall, &[("y", v)]).unwrap());
            expected_rolled_back.push(("y", step, wall, v));
        }
    }

    let dirs = [
        single.0.as_path(),
        resumed.0.as_path(),
        crashed.0.as_path(),
        rolled_back.0.as_path(),
    ];
    let (seen, versions) = read_with_tensorboard(&dirs);
    let expected = [
        expected_single,
        expected_resumed,
        expected_crashed,
        expected_rolled_back,
    ];
    for ((dir, seen), (expected, version)) in
        dirs.iter().zip(seen).zip(expected.iter().zip(versions))
    {
        let mut want = Seen::new();
        for &(tag, step, wall, v) in expected {
            want.entry(tag.to_owned())
                .or_default()
                .push((step, wall.to_bits(), v.to_bits()));
        }
        assert_eq!(
            version,
            2.0,
            "{}: TensorBoard's file_version",
            dir.display()
        );
        for (tag, points) in &want {
            assert_eq!(
                seen.get(tag),
                Some(points),
                "{}: tag {tag} as TensorBoard reads it",
                dir.display()
            );
        }
        assert_eq!(seen, want, "{}: the tags TensorBoard finds", dir.display());
        assert_eq!(
            read_with_rust(dir),
            want,
            "{}: this crate's reader",
            dir.display()
        );
    }
}
