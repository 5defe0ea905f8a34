//! Reading events files back: the scalars of a file or of a whole log folder, both CRCs of
//! every record checked; and the two ways of resuming: [`last_step`] (the steps a resumed
//! writer skips) or [`truncate_after`] (roll the folder back to a checkpoint's step first).
//!
//! Like TensorBoard, a truncated last record (a crash mid-write) is not an error: the
//! records before it are returned and the reason is in [`EventFile::problems`].

use crate::error::TbError;
use crate::proto::Event;
use crate::record::{split_records, ReadProblem};
use prost::Message;
use std::path::{Path, PathBuf};

/// One scalar as read back.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalarEvent {
    /// The curve's name.
    pub tag: String,
    /// The x coordinate.
    pub step: i64,
    /// The value, exactly as written.
    pub value: f32,
    /// Seconds since the Unix epoch of the event holding it.
    pub wall_time: f64,
}

/// What one events file holds.
#[derive(Debug, Clone, PartialEq)]
pub struct EventFile {
    /// The file.
    pub path: PathBuf,
    /// The `file_version` of its first event, e.g. `"brain.Event:2"` (None if absent).
    pub file_version: Option<String>,
    /// Its scalars (`simple_value`s), in file order. Values of other kinds are not returned.
    pub scalars: Vec<ScalarEvent>,
    /// The greatest step of the file's events that carry a summary (of any kind).
    pub last_step: Option<i64>,
    /// Records that could not be used, in file order: a truncated tail, corrupt records.
    pub problems: Vec<ReadProblem>,
}

/// Whether a file name is an events file's: TensorBoard takes every name containing
/// `tfevents`.
pub fn is_events_file_name(name: &str) -> bool {
    name.contains("tfevents")
}

/// The events files of `dir` (not of its subfolders), in name order, which is the order
/// TensorBoard reads them in. A folder that does not exist has none.
pub fn event_files(dir: &Path) -> Result<Vec<PathBuf>, TbError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(TbError::ReadDir {
                dir: dir.to_path_buf(),
                source,
            })
        }
    };
    let mut files = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|source| TbError::ReadDir {
            dir: dir.to_path_buf(),
            source,
        })?;
        let is_file = entry.file_type().is_ok_and(|t| t.is_file());
        if is_file && is_events_file_name(&entry.file_name().to_string_lossy()) {
            files.push(entry.path());
        }
    }
    files.sort();
    Ok(files)
}

/// Reads one events file.
pub fn read_event_file(path: &Path) -> Result<EventFile, TbError> {
    let bytes = std::fs::read(path).map_err(|source| TbError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let (records, mut problems) = split_records(&bytes);
    let mut file = EventFile {
        path: path.to_path_buf(),
        file_version: None,
        scalars: Vec::new(),
        last_step: None,
        problems: Vec::new(),
    };
    let mut decode_problems = Vec::new();
    for record in records {
        let event = match Event::decode(record.data) {
            Ok(event) => event,
            Err(e) => {
                decode_problems.push(ReadProblem::Decode {
                    offset: record.offset,
                    reason: e.to_string(),
                });
                continue;
            }
        };
        if file.file_version.is_none() {
            file.file_version = event.file_version;
        }
        if let Some(summary) = event.summary {
            file.last_step = Some(file.last_step.map_or(event.step, |s| s.max(event.step)));
            for value in summary.value {
                if let Some(v) = value.simple_value {
                    file.scalars.push(ScalarEvent {
                        tag: value.tag,
                        step: event.step,
                        value: v,
                        wall_time: event.wall_time,
                    });
                }
            }
        }
    }
    problems.extend(decode_problems);
    problems.sort_by_key(problem_offset);
    file.problems = problems;
    Ok(file)
}

fn problem_offset(p: &ReadProblem) -> u64 {
    match p {
        ReadProblem::Truncated { offset, .. }
        | ReadProblem::LengthChecksum { offset, .. }
        | ReadProblem::DataChecksum { offset, .. }
        | ReadProblem::Decode { offset, .. } => *offset,
    }
}

/// Reads every events file of `dir`, in name order (see [`event_files`]).
pub fn read_events(dir: &Path) -> Result<Vec<EventFile>, TbError> {
    event_files(dir)?
        .iter()
        .map(|path| read_event_file(path))
        .collect()
}

/// The greatest step already written in `dir` (over all its events files, events with a
/// summary only; a truncated or corrupt record does not count), or None when there is none
/// (no folder, no files, no scalars yet). A resumed run writes only steps after it; see
/// [`EventWriter::resume`](crate::EventWriter::resume).
pub fn last_step(dir: &Path) -> Result<Option<i64>, TbError> {
    Ok(read_events(dir)?.iter().filter_map(|f| f.last_step).max())
}

/// Rolls `dir` back to `step`: cuts each events file just before its first event with a
/// summary at a step after `step` (and before a truncated last record, the trace of a crash),
/// so that the folder ends where a checkpoint at `step` ends, as `metrics.csv` is cut back on
/// resume. Files are only shortened, at record boundaries, never rewritten; a file's first
/// record (`file_version`) has no summary and always stays. Assumes each file was written in
/// step order, as a training run writes it (a lower step after a higher one in the same file
/// goes too). Returns how many scalars were removed.
///
/// A TensorBoard already showing the folder keeps what it loaded until it is restarted.
pub fn truncate_after(dir: &Path, step: i64) -> Result<usize, TbError> {
    let mut removed = 0;
    for path in event_files(dir)? {
        let bytes = std::fs::read(&path).map_err(|source| TbError::Read {
            path: path.clone(),
            source,
        })?;
        let (records, problems) = split_records(&bytes);
        let mut cut = problems.iter().find_map(|p| match p {
            ReadProblem::Truncated { offset, .. } => Some(*offset),
            _ => None,
        });
        let mut later = 0;
        for record in &records {
            let Ok(event) = Event::decode(record.data) else {
                continue;
            };
            let Some(summary) = event.summary else {
                continue;
            };
            if cut.is_none_or(|c| record.offset < c) && event.step > step {
                cut = Some(record.offset);
            }
            if cut.is_some_and(|c| record.offset >= c) {
                later += summary
                    .value
                    .iter()
                    .filter(|v| v.simple_value.is_some())
                    .count();
            }
        }
        let Some(cut) = cut else {
            continue;
        };
        std::fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .and_then(|f| f.set_len(cut).and_then(|()| f.sync_all()))
            .map_err(|source| TbError::Write {
                path: path.clone(),
                source,
            })?;
        removed += later;
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_dir::TestDir;
    use crate::EventWriter;

    fn tags_steps_values(scalars: &[ScalarEvent]) -> Vec<(&str, i64, u32)> {
        scalars
            .iter()
            .map(|s| (s.tag.as_str(), s.step, s.value.to_bits()))
            .collect()
    }

    #[test]
    fn round_trip_keeps_tags_steps_values_and_wall_times_exactly() {
        let dir = TestDir::new("roundtrip");
        let specials = [
            0.0f32,
            -0.0,
            1.0 / 3.0,
            f32::MIN_POSITIVE / 8.0, // subnormal
            f32::MAX,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        let mut w = EventWriter::create(dir.path()).unwrap();
        let mut expected = Vec::new();
        for (i, &v) in specials.iter().enumerate() {
            let step = (i as i64 - 2) * 1_000_000_007; // negative, zero and large steps
            let wall = 1.7e9 + i as f64 * 0.123_456_789;
            w.add_scalar("special/value", step, v, wall).unwrap();
            expected.push(ScalarEvent {
                tag: "special/value".into(),
                step,
                value: v,
                wall_time: wall,
            });
        }
        w.add_scalars(
            99,
            2e9,
            &[
                ("train/return", 500.0),
                ("loss/policy", -0.0125),
                ("ünïcode tag", 7.0),
            ],
        )
        .unwrap();
        for (tag, value) in [
            ("train/return", 500.0),
            ("loss/policy", -0.0125),
            ("ünïcode tag", 7.0),
        ] {
            expected.push(ScalarEvent {
                tag: tag.into(),
                step: 99,
                value,
                wall_time: 2e9,
            });
        }
        let path = w.path().to_path_buf();
        w.close().unwrap();

        let files = read_events(dir.path()).unwrap();
        assert_eq!(files.len(), 1);
        let f = &files[0];
        assert_eq!(f.path, path);
        assert_eq!(f.file_version.as_deref(), Some("brain.Event:2"));
        assert!(f.problems.is_empty(), "{:?}", f.problems);
        assert_eq!(tags_steps_values(&f.scalars), tags_steps_values(&expected));
        let walls: Vec<u64> = f.scalars.iter().map(|s| s.wall_time.to_bits()).collect();
        let want: Vec<u64> = expected.iter().map(|s| s.wall_time.to_bits()).collect();
        assert_eq!(walls, want);
        assert_eq!(f.last_step, Some(5 * 1_000_000_007));
    }

    #[test]
    fn a_truncated_last_record_is_skipped_with_its_reason() {
        let dir = TestDir::new("truncated");
        let mut w = EventWriter::create(dir.path()).unwrap();
        for step in 1..=3 {
            w.add_scalars(step, 1.0, &[("a", step as f32), ("b", -(step as f32))])
                .unwrap();
        }
        let path = w.path().to_path_buf();
        w.close().unwrap();
        let full = std::fs::read(&path).unwrap();
        // A crash in the middle of writing step 3's record.
        std::fs::write(&path, &full[..full.len() - 7]).unwrap();

        let f = read_event_file(&path).unwrap();
        assert_eq!(
            tags_steps_values(&f.scalars),
            [
                ("a", 1, 1f32.to_bits()),
                ("b", 1, (-1f32).to_bits()),
                ("a", 2, 2f32.to_bits()),
                ("b", 2, (-2f32).to_bits()),
            ]
        );
        assert_eq!(f.last_step, Some(2));
        assert_eq!(f.problems.len(), 1, "{:?}", f.problems);
        let reason = f.problems[0].to_string();
        assert!(
            matches!(f.problems[0], ReadProblem::Truncated { part: "data", .. }),
            "{reason}"
        );
        assert!(
            reason.contains("truncated") && reason.contains("crash"),
            "{reason}"
        );
        assert_eq!(last_step(dir.path()).unwrap(), Some(2));
    }

    #[test]
    fn a_record_that_is_not_an_event_is_skipped_and_reported() {
        let dir = TestDir::new("garbage");
        let mut w = EventWriter::create(dir.path()).unwrap();
        w.add_scalar("a", 1, 1.0, 1.0).unwrap();
        let path = w.path().to_path_buf();
        w.close().unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        // A well-framed record whose data is an invalid protobuf (a field of wire type 7).
        crate::record::encode_record(&[0x0F, 0xFF], &mut bytes);
        let mut tail = Vec::new();
        crate::record::encode_record(
            &crate::proto::Event {
                step: 2,
                summary: Some(crate::proto::Summary {
                    value: vec![crate::proto::SummaryValue {
                        tag: "a".into(),
                        simple_value: Some(2.0),
                    }],
                }),
                ..Default::default()
            }
            .encode_to_vec(),
            &mut tail,
        );
        bytes.extend_from_slice(&tail);
        std::fs::write(&path, &bytes).unwrap();
        let f = read_event_file(&path).unwrap();
        assert_eq!(f.scalars.len(), 2);
        assert!(
            matches!(f.problems[..], [ReadProblem::Decode { .. }]),
            "{:?}",
            f.problems
        );
        assert!(f.problems[0].to_string().contains("not a valid Event"));
    }

    #[test]
    fn last_step_spans_the_files_of_a_folder() {
        let dir = TestDir::new("last_step");
        assert_eq!(last_step(&dir.path().join("missing")).unwrap(), None);
        assert_eq!(last_step(dir.path()).unwrap(), None);
        let w = EventWriter::create(dir.path()).unwrap();
        drop(w);
        assert_eq!(last_step(dir.path()).unwrap(), None, "a header has no step");
        let mut w = EventWriter::create(dir.path()).unwrap();
        w.add_scalar("a", 40, 1.0, 1.0).unwrap();
        w.add_scalar("a", 30, 1.0, 1.0).unwrap();
        drop(w);
        let mut w = EventWriter::create(dir.path()).unwrap();
        w.add_scalar("b", 35, 1.0, 1.0).unwrap();
        drop(w);
        std::fs::write(dir.path().join("notes.txt"), b"not an events file").unwrap();
        assert_eq!(event_files(dir.path()).unwrap().len(), 3);
        assert_eq!(last_step(dir.path()).unwrap(), Some(40));
    }

    #[test]
    fn truncate_after_rolls_a_folder_back_to_a_step() {
        let dir = TestDir::new("truncate_after");
        let mut w = EventWriter::create(dir.path()).unwrap();
        for step in 1..=5 {
            w.add_scalars(step, 1.0, &[("a", 1.0), ("b", 2.0)]).unwrap();
        }
        drop(w);
        let mut w = EventWriter::create(dir.path()).unwrap();
        for step in 6..=8 {
            w.add_scalar("a", step, 1.0, 1.0).unwrap();
        }
        let second = w.path().to_path_buf();
        w.close().unwrap();
        // The second file also ends in a torn record.
        let mut bytes = std::fs::read(&second).unwrap();
        bytes.extend_from_slice(&[1, 2, 3]);
        std::fs::write(&second, &bytes).unwrap();

        assert_eq!(
            truncate_after(dir.path(), 8).unwrap(),
            0,
            "only the torn tail goes"
        );
        assert!(read_event_file(&second).unwrap().problems.is_empty());
        assert_eq!(truncate_after(dir.path(), 3).unwrap(), 2 * 2 + 3);
        assert_eq!(last_step(dir.path()).unwrap(), Some(3));
        let files = read_events(dir.path()).unwrap();
        assert_eq!(
            files.len(),
            2,
            "a file rolled back entirely keeps its header"
        );
        assert_eq!(files[0].scalars.len(), 6);
        assert!(files[1].scalars.is_empty() && files[1].problems.is_empty());
        assert_eq!(files[1].file_version.as_deref(), Some("brain.Event:2"));
        assert_eq!(truncate_after(dir.path(), -1).unwrap(), 6);
        assert_eq!(last_step(dir.path()).unwrap(), None);
        assert_eq!(truncate_after(&dir.path().join("missing"), 0).unwrap(), 0);
    }

    #[test]
    fn a_resumed_writer_never_writes_a_step_twice() {
        let dir = TestDir::new("resume");
        let mut w = EventWriter::resume(dir.path()).unwrap();
        assert_eq!(w.skip_through(), None, "a fresh folder skips nothing");
        for step in [0, 512, 1024] {
            assert!(w.add_scalars(step, 1.0, &[("x", step as f32)]).unwrap());
        }
        drop(w);
        // The run resumes from a checkpoint at step 512 and redoes 1024 with another value.
        let mut w = EventWriter::resume(dir.path()).unwrap();
        assert_eq!(w.skip_through(), Some(1024));
        assert!(!w.writes_step(1024) && w.writes_step(1025));
        assert!(!w.add_scalars(1024, 2.0, &[("x", -1.0)]).unwrap());
        assert!(!w.add_scalar("x", 600, -1.0, 2.0).unwrap());
        assert!(w.add_scalars(1536, 2.0, &[("x", 1536.0)]).unwrap());
        drop(w);
        let files = read_events(dir.path()).unwrap();
        assert_eq!(files.len(), 2);
        let all: Vec<(i64, f32)> = files
            .iter()
            .flat_map(|f| f.scalars.iter().map(|s| (s.step, s.value)))
            .collect();
        assert_eq!(
            all,
            [(0, 0.0), (512, 512.0), (1024, 1024.0), (1536, 1536.0)]
        );
    }
}
