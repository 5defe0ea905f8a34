//! TensorBoard event files in plain Rust (no libtorch, no TensorFlow, no protoc): write
//! scalar curves that TensorBoard shows, and read them back (checked) to resume a run
//! without writing a step twice.
//!
//! ```no_run
//! use proxima_tensorboard::{truncate_after, unix_time_now, EventWriter};
//! # fn main() -> Result<(), proxima_tensorboard::TbError> {
//! let dir = std::path::Path::new("runs/demo/tensorboard");
//! # let resuming = false; let checkpoint_env_steps = 0i64;
//! let mut tb = if resuming {
//!     // Optional: forget what came after the checkpoint, as metrics.csv does.
//!     truncate_after(dir, checkpoint_env_steps)?;
//!     EventWriter::resume(dir)? // skips every step already in `dir`
//! } else {
//!     EventWriter::create(dir)? // (a fresh run in a used folder: empty it first)
//! };
//! // One row per update, x = environment steps.
//! tb.add_scalars(2048, unix_time_now(), &[("train/return", 21.5), ("loss/value", 0.25)])?;
//! tb.close()?;
//! # Ok(()) }
//! ```
//!
//! # Layout
//!
//! - [`crc`]: CRC32C (Castagnoli) and TFRecord's masked form of it.
//! - [`record`]: TFRecord framing (length, masked CRC of the length, data, masked CRC of
//!   the data): encoding one record, and splitting a file's bytes back into checked records,
//!   with a [`ReadProblem`] for a truncated or corrupt one.
//! - [`proto`]: the protobuf messages written, as `prost` structs with TensorBoard's field
//!   numbers (`Event`, `Summary`, `Summary.Value`, `SourceMetadata`).
//! - [`writer`]: [`EventWriter`], one new events file per writer, buffered; file naming.
//! - [`reader`]: [`read_events`] / [`read_event_file`] (scalars back, both CRCs checked),
//!   and the resume helpers: [`last_step`] (what a resumed writer skips) and
//!   [`truncate_after`] (roll a folder back to a checkpoint's step instead).
//! - [`error`]: [`TbError`], the I/O failures, each naming its file.
//!
//! # Format
//!
//! An events file is a sequence of TFRecords, each holding one serialized
//! `tensorboard.Event` (tensorboard/compat/proto/event.proto). The first says
//! `file_version: "brain.Event:2"`; each later one carries a `Summary` of `simple_value`
//! scalars at one step. TensorBoard reads every events file of a folder, in name order, so a
//! resumed run appends by opening a new file in the same folder (nothing is rewritten).

pub mod crc;
pub mod error;
pub mod proto;
pub mod reader;
pub mod record;
pub mod writer;

pub use error::TbError;
pub use reader::{
    event_files, last_step, read_event_file, read_events, truncate_after, EventFile, ScalarEvent,
};
pub use record::ReadProblem;
pub use writer::{unix_time_now, EventWriter, FILE_VERSION};

/// A fresh folder under the system's temporary folder, removed on drop (unit tests).
#[cfg(test)]
pub(crate) mod test_dir {
    use std::path::{Path, PathBuf};

    pub struct TestDir(PathBuf);

    impl TestDir {
        pub fn new(name: &str) -> Self {
            use std::sync::atomic::{AtomicU64, Ordering};
            static N: AtomicU64 = AtomicU64::new(0);
            let n = N.fetch_add(1, Ordering::Relaxed);
            let dir = std::env::temp_dir().join(format!(
                "proxima-tensorboard-{name}-{}-{n}",
                std::process::id()
            ));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }

        pub fn path(&self) -> &Path {
            &self.0
        }
    }

    impl Drop for TestDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}
