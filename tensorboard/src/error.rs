//! The errors of writing and reading events files: I/O failures, each naming the file or
//! folder and the operation. A truncated or corrupt record is not an error but a
//! [`ReadProblem`](crate::ReadProblem) reported next to what could be read.

use std::path::PathBuf;

/// What went wrong, and on which file or folder.
#[derive(Debug, thiserror::Error)]
pub enum TbError {
    /// The log folder could not be created.
    #[error("cannot create the TensorBoard log folder {}: {source}", dir.display())]
    CreateDir {
        /// The folder.
        dir: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A new events file could not be created.
    #[error("cannot create the TensorBoard events file {}: {source}", path.display())]
    CreateFile {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// Writing, flushing or syncing an events file failed (a full disk, a removed folder).
    #[error("cannot write the TensorBoard events file {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A log folder could not be listed.
    #[error("cannot list the TensorBoard log folder {}: {source}", dir.display())]
    ReadDir {
        /// The folder.
        dir: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// An events file could not be read.
    #[error("cannot read the TensorBoard events file {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
}
