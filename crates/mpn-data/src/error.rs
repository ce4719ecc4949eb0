//! The one error type of `mpn-data`.

use std::path::PathBuf;

/// Everything that can go wrong while generating, merging or reading a dataset, or while
/// generating a command.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DataError {
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory involved.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A JSON file could not be parsed, or a field is missing, unknown or out of range.
    #[error("{}: field `{field}`: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// The offending field (dotted path), or `-` when the file as a whole is broken.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A file's content does not match what its manifest promises (checksum, shapes,
    /// counts, missing tensors).
    #[error("{}: {message}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What does not match.
        message: String,
    },
    /// An argument or configuration value is invalid.
    #[error("invalid `{what}`: {message}")]
    InvalidArgument {
        /// Which argument.
        what: &'static str,
        /// Why it is rejected.
        message: String,
    },
    /// The output location holds something we refuse to overwrite.
    #[error("{}: {message}", path.display())]
    Refused {
        /// The location.
        path: PathBuf,
        /// Why, and how to proceed (e.g. `--force`).
        message: String,
    },
    /// Another process is writing into this directory (it holds the directory's lock).
    #[error("{} is in use by another writer{}; wait for it to finish or choose another directory", path.display(), pid.map(|p| format!(" (pid {p})")).unwrap_or_default())]
    Locked {
        /// The directory.
        path: PathBuf,
        /// The holder's process id, as its lock file records it.
        pid: Option<u32>,
    },
    /// The job stopped at a safe point because a stop was requested (e.g. SIGTERM).
    #[error("interrupted: {message}")]
    Interrupted {
        /// What was completed and how to continue.
        message: String,
    },
    /// The simulator rejected a request.
    #[error(transparent)]
    Sim(#[from] mpn_sim::SimError),
}

/// Result alias for this crate.
pub type Result<T, E = DataError> = std::result::Result<T, E>;

impl DataError {
    /// A [`DataError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DataError::Io {
            path: path.into(),
            source,
        }
    }

    /// A [`DataError::Format`] for `path` and `field`.
    pub fn format(
        path: impl Into<PathBuf>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        DataError::Format {
            path: path.into(),
            field: field.into(),
            message: message.into(),
        }
    }

    /// A [`DataError::Corrupt`] for `path`.
    pub fn corrupt(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        DataError::Corrupt {
            path: path.into(),
            message: message.into(),
        }
    }
}
