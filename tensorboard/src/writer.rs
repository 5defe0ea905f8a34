//! [`EventWriter`]: writes one new events file in a log folder, buffered.
//!
//! The file is named `events.out.tfevents.<unix seconds, 10 digits>.<hostname>.<pid>.<n>`,
//! as TensorFlow and TensorBoard's own writers name theirs (`n` counts the writers of this
//! process, so two writers in one second get two files). It is created new, never opened
//! for appending: TensorBoard reads every events file of a folder, so a resumed run continues
//! its curves in a second file of the same folder. Its name always sorts after the names
//! already there (see `file_name`), as TensorBoard reads files in name order.

use crate::error::TbError;
use crate::proto::{Event, SourceMetadata, Summary, SummaryValue};
use crate::record::encode_record;
use prost::Message;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The `file_version` of the first record: the current version of the events format.
pub const FILE_VERSION: &str = "brain.Event:2";

/// The `source_metadata.writer` of the first record.
pub const WRITER_NAME: &str = "proxima-tensorboard";

/// The default of [`EventWriter::set_flush_interval`]: data reaches the file (and a
/// TensorBoard watching it) at most this long after it was added.
pub const DEFAULT_FLUSH_INTERVAL: Duration = Duration::from_secs(1);

/// Writers made by this process so far: the `<n>` of the file names.
static WRITERS: AtomicU64 = AtomicU64::new(0);

/// Seconds since the Unix epoch, as TensorBoard's `wall_time` wants them.
pub fn unix_time_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The host's name, reduced to characters that are safe in a file name.
fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most buf.len() bytes into buf.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    let len = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    let name: String = if rc == 0 {
        String::from_utf8_lossy(&buf[..len])
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                    c
                } else {
                    '_'
                }
            })
            .collect()
    } else {
        String::new()
    };
    if name.is_empty() {
        "localhost".into()
    } else {
        name
    }
}

const PREFIX: &str = "events.out.tfevents.";

/// The greatest name (in byte order) of the folder's files that start like ours.
fn last_events_file_name(dir: &Path) -> Result<Option<String>, TbError> {
    Ok(crate::reader::event_files(dir)?
        .iter()
        .filter_map(|p| p.file_name()?.to_str().map(str::to_owned))
        .filter(|name| name.starts_with(PREFIX))
        .max())
}

/// The name of a new file: `events.out.tfevents.<secs>.<host>.<pid>.<n>` with `secs` the
/// current time, unless that would not sort after `last` (the greatest existing name).
/// TensorBoard reads a folder's files in name order and, while watching it, only picks up
/// new files that sort after the one it is reading; so a file of a learner restarted in
/// the same second (a pid of more digits, a larger `n`, sorting first) or after the clock
/// went back takes the seconds of `last` plus one instead. Only the name changes: the
/// records keep their true wall times.
fn file_name(now: u64, last: Option<&str>, host: &str, pid: u32, n: u64) -> String {
    let name = |secs: u64| format!("{PREFIX}{secs:010}.{host}.{pid}.{n}");
    let candidate = name(now);
    let Some(last) = last else {
        return candidate;
    };
    if candidate.as_str() > last {
        return candidate;
    }
    let last_secs = last
        .strip_prefix(PREFIX)
        .and_then(|rest| rest.get(..10))
        .filter(|digits| digits.bytes().all(|b| b.is_ascii_digit()))
        .and_then(|digits| digits.parse::<u64>().ok());
    match last_secs {
        Some(secs) if secs < 9_999_999_999 => name(secs + 1),
        _ => candidate,
    }
}

/// Writes TensorBoard scalars into a new events file of a log folder.
///
/// Records are buffered; they reach the file on [`flush`](Self::flush), when the flush
/// interval has passed since the last flush (checked at each write), on
/// [`close`](Self::close), and when the writer is dropped (errors there are lost: call
/// `close` to see them). A process killed outright loses at most the buffered records, and
/// a record cut in half by it is recognised and skipped by every reader.
pub struct EventWriter {
    path: PathBuf,
    out: BufWriter<File>,
    /// One encoded Event, then its framed record: reused across writes.
    event_buf: Vec<u8>,
    record_buf: Vec<u8>,
    flush_interval: Option<Duration>,
    last_flush: Instant,
    skip_through: Option<i64>,
}

impl std::fmt::Debug for EventWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EventWriter")
            .field("path", &self.path)
            .field("flush_interval", &self.flush_interval)
            .field("skip_through", &self.skip_through)
            .finish_non_exhaustive()
    }
}

impl EventWriter {
    /// Creates `dir` if needed and a new events file in it, and writes the file's first
    /// record (`file_version: "brain.Event:2"`). Every step given later is written.
    pub fn create(dir: &Path) -> Result<Self, TbError> {
        std::fs::create_dir_all(dir).map_err(|source| TbError::CreateDir {
            dir: dir.to_path_buf(),
            source,
        })?;
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let last_name = last_events_file_name(dir)?;
        let (host, pid) = (hostname(), std::process::id());
        let (path, file) = loop {
            let n = WRITERS.fetch_add(1, Ordering::Relaxed);
            let name = file_name(now, last_name.as_deref(), &host, pid, n);
            let path = dir.join(name);
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(file) => break (path, file),
                Err(e) if e.kind() == ErrorKind::AlreadyExists => continue,
                Err(source) => return Err(TbError::CreateFile { path, source }),
            }
        };
        let mut writer = Self {
            path,
            out: BufWriter::new(file),
            event_buf: Vec::new(),
            record_buf: Vec::new(),
            flush_interval: Some(DEFAULT_FLUSH_INTERVAL),
            last_flush: Instant::now(),
            skip_through: None,
        };
        writer.write_event(&Event {
            wall_time: unix_time_now(),
            file_version: Some(FILE_VERSION.into()),
            source_metadata: Some(SourceMetadata {
                writer: WRITER_NAME.into(),
            }),
            ..Default::default()
        })?;
        // A reader sees a valid (empty) events file from the start.
        writer.flush()?;
        Ok(writer)
    }

    /// For a resumed run: reads the steps already in `dir` ([`last_step`](crate::last_step)),
    /// then [`create`](Self::create)s a new file. The `add_*` methods of this writer skip
    /// every step up to and including that last step, so no step is written twice however
    /// far the run rolled back (to its last checkpoint) before continuing.
    pub fn resume(dir: &Path) -> Result<Self, TbError> {
        let skip_through = crate::reader::last_step(dir)?;
        let mut writer = Self::create(dir)?;
        writer.skip_through = skip_through;
        Ok(writer)
    }

    /// The events file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The last step already in the folder when this writer was made by
    /// [`resume`](Self::resume): steps up to it are skipped. `None` for a writer made by
    /// [`create`](Self::create) or a folder without scalars.
    pub fn skip_through(&self) -> Option<i64> {
        self.skip_through
    }

    /// Whether a value at `step` would be written (it is after [`skip_through`](Self::skip_through)).
    pub fn writes_step(&self, step: i64) -> bool {
        self.skip_through.is_none_or(|last| step > last)
    }

    /// How long added records may wait in the buffer: after each write the buffer is flushed
    /// when this much time has passed since the last flush. `None` flushes only on
    /// [`flush`](Self::flush), [`close`](Self::close), drop, or when the buffer is full.
    /// Default: [`DEFAULT_FLUSH_INTERVAL`].
    pub fn set_flush_interval(&mut self, interval: Option<Duration>) {
        self.flush_interval = interval;
    }

    /// Writes one scalar: `value` of the curve `tag` at x = `step`, measured at `wall_time`
    /// (seconds since the Unix epoch, e.g. [`unix_time_now`]). Returns whether it was written
    /// (false: a step already in the folder, see [`resume`](Self::resume)).
    pub fn add_scalar(
        &mut self,
        tag: &str,
        step: i64,
        value: f32,
        wall_time: f64,
    ) -> Result<bool, TbError> {
        self.add_scalars(step, wall_time, &[(tag, value)])
    }

    /// Writes several scalars of one step as one record (one Event whose Summary holds a
    /// value per tag): what one row of metrics needs, in a fraction of the bytes of one
    /// record per value. Writes nothing for an empty `values`. Returns whether it was
    /// written, as [`add_scalar`](Self::add_scalar).
    ///
    /// Values are written as given, NaN and infinities included (TensorBoard shows them as
    /// such); leave out a value that does not exist yet rather than writing NaN for it.
    pub fn add_scalars(
        &mut self,
        step: i64,
        wall_time: f64,
        values: &[(&str, f32)],
    ) -> Result<bool, TbError> {
        if !self.writes_step(step) {
            return Ok(false);
        }
        if values.is_empty() {
            return Ok(true);
        }
        let summary = Summary {
            value: values
                .iter()
                .map(|&(tag, value)| SummaryValue {
                    tag: tag.to_owned(),
                    simple_value: Some(value),
                })
                .collect(),
        };
        self.write_event(&Event {
            wall_time,
            step,
            summary: Some(summary),
            ..Default::default()
        })?;
        Ok(true)
    }

    /// Writes any [`Event`] as the next record, as given (no step is skipped here).
    pub fn write_event(&mut self, event: &Event) -> Result<(), TbError> {
        self.event_buf.clear();
        event
            .encode(&mut self.event_buf)
            .expect("a Vec grows as needed");
        self.record_buf.clear();
        encode_record(&self.event_buf, &mut self.record_buf);
        let path = &self.path;
        self.out
            .write_all(&self.record_buf)
            .map_err(|source| TbError::Write {
                path: path.clone(),
                source,
            })?;
        if self
            .flush_interval
            .is_some_and(|every| self.last_flush.elapsed() >= every)
        {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes the buffered records to the file (the operating system's cache; see
    /// [`close`](Self::close) for the disk).
    pub fn flush(&mut self) -> Result<(), TbError> {
        self.last_flush = Instant::now();
        self.out.flush().map_err(|source| TbError::Write {
            path: self.path.clone(),
            source,
        })
    }

    /// Flushes, syncs the file to disk and closes it, reporting any error that dropping the
    /// writer would have lost.
    pub fn close(mut self) -> Result<(), TbError> {
        self.flush()?;
        self.out
            .get_ref()
            .sync_all()
            .map_err(|source| TbError::Write {
                path: self.path.clone(),
                source,
            })
    }
}

impl Drop for EventWriter {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_dir::TestDir;

    #[test]
    fn file_name_follows_tensorboards_pattern() {
        let dir = TestDir::new("name");
        let before = unix_time_now() as u64;
        let w = EventWriter::create(dir.path()).unwrap();
        let name = w.path().file_name().unwrap().to_str().unwrap().to_owned();
        let parts: Vec<&str> = name
            .strip_prefix("events.out.tfevents.")
            .unwrap_or_else(|| panic!("{name}"))
            .split('.')
            .collect();
        let secs: u64 = parts[0].parse().unwrap();
        assert_eq!(parts[0].len(), 10, "{name}");
        assert!(secs >= before && secs <= before + 5, "{name}");
        assert_eq!(parts[parts.len() - 2], std::process::id().to_string());
        parts[parts.len() - 1].parse::<u64>().unwrap();
        assert!(!hostname().is_empty());
        // A second writer in the same second and process gets another file, after it.
        let w2 = EventWriter::create(dir.path()).unwrap();
        assert!(w2.path() > w.path(), "{:?} {:?}", w2.path(), w.path());
    }

    #[test]
    fn a_new_file_always_sorts_after_the_folders_last() {
        let at = |secs: u64| format!("events.out.tfevents.{secs:010}.host.77.0");
        let now = 1_700_000_000;
        assert_eq!(file_name(now, None, "host", 77, 0), at(now));
        assert_eq!(file_name(now, Some(&at(now - 1)), "host", 77, 0), at(now));
        // The same second, a pid or n that sorts first ("10000" < "9999"): one second on.
        let last = format!("events.out.tfevents.{now:010}.host.9999.0");
        let name = file_name(now, Some(&last), "host", 10000, 0);
        assert_eq!(
            name,
            format!("events.out.tfevents.{:010}.host.10000.0", now + 1)
        );
        let last = format!("events.out.tfevents.{now:010}.host.77.9");
        let name = file_name(now, Some(&last), "host", 77, 10);
        assert!(name > last, "{name}");
        // The clock went back an hour.
        let name = file_name(now - 3600, Some(&at(now)), "host", 77, 0);
        assert_eq!(name, at(now + 1));
        // A name this crate cannot continue: the current time, as best it can.
        let odd = "events.out.tfevents.zzz";
        assert_eq!(file_name(now, Some(odd), "host", 77, 0), at(now));

        let dir = TestDir::new("order");
        let future = unix_time_now() as u64 + 1000;
        std::fs::write(dir.path().join(at(future)), b"").unwrap();
        let w = EventWriter::create(dir.path()).unwrap();
        let name = w.path().file_name().unwrap().to_str().unwrap().to_owned();
        assert!(
            name.starts_with(&format!("events.out.tfevents.{:010}.", future + 1)),
            "{name}"
        );
    }

    #[test]
    fn the_header_is_on_disk_before_any_scalar() {
        let dir = TestDir::new("header");
        let w = EventWriter::create(&dir.path().join("nested/run")).unwrap();
        let file = crate::read_event_file(w.path()).unwrap();
        assert_eq!(file.file_version.as_deref(), Some(FILE_VERSION));
        assert!(file.scalars.is_empty() && file.problems.is_empty());
        assert!(std::fs::metadata(w.path()).unwrap().len() > 16);
    }

    #[test]
    fn records_wait_in_the_buffer_until_a_flush_or_drop() {
        let dir = TestDir::new("buffer");
        let mut w = EventWriter::create(dir.path()).unwrap();
        w.set_flush_interval(None);
        let path = w.path().to_path_buf();
        let header_len = std::fs::metadata(&path).unwrap().len();
        assert!(w.add_scalar("x", 1, 1.0, 1.0).unwrap());
        assert_eq!(std::fs::metadata(&path).unwrap().len(), header_len);
        w.flush().unwrap();
        let after_flush = std::fs::metadata(&path).unwrap().len();
        assert!(after_flush > header_len);
        w.add_scalar("x", 2, 2.0, 2.0).unwrap();
        drop(w);
        assert!(std::fs::metadata(&path).unwrap().len() > after_flush);
        assert_eq!(crate::read_event_file(&path).unwrap().scalars.len(), 2);
    }

    #[test]
    fn a_zero_interval_flushes_every_write() {
        let dir = TestDir::new("interval");
        let mut w = EventWriter::create(dir.path()).unwrap();
        w.set_flush_interval(Some(Duration::ZERO));
        w.add_scalars(5, 1.0, &[("a", 1.0), ("b", 2.0)]).unwrap();
        let on_disk = crate::read_event_file(w.path()).unwrap();
        assert_eq!(on_disk.scalars.len(), 2);
        w.close().unwrap();
    }

    #[test]
    fn empty_values_write_nothing() {
        let dir = TestDir::new("empty");
        let mut w = EventWriter::create(dir.path()).unwrap();
        assert!(w.add_scalars(3, 1.0, &[]).unwrap());
        let path = w.path().to_path_buf();
        w.close().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let (records, problems) = crate::record::split_records(&bytes);
        assert_eq!((records.len(), problems.len()), (1, 0));
    }

    #[test]
    fn errors_name_the_path() {
        let dir = TestDir::new("errors");
        let blocker = dir.path().join("a_file");
        std::fs::write(&blocker, b"not a folder").unwrap();
        let err = EventWriter::create(&blocker.join("logs")).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, TbError::CreateDir { .. }), "{err:?}");
        assert!(
            msg.contains("a_file/logs") && msg.contains("cannot create"),
            "{msg}"
        );
    }
}
