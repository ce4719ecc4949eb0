//! The one error type of `mpn-train`.

use std::path::PathBuf;

/// Everything that can go wrong while building, training, saving or loading the MPN.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory involved.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A JSON or TOML file could not be parsed, or a field is missing, unknown or out of range.
    #[error("{}: field `{field}`: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// The offending field (dotted path), or `-` when the file as a whole is broken.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A file's content does not match what its manifest or checkpoint promises
    /// (checksum, shapes, counts, missing tensors).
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
    /// Training stopped after an optimizer step because a stop was requested (e.g. SIGTERM),
    /// with a mid-epoch checkpoint written: `--resume` continues exactly.
    #[error("interrupted at epoch {epoch} step {step}; the checkpoint in {} resumes exactly", dir.display())]
    Interrupted {
        /// The epoch in progress (1-based).
        epoch: usize,
        /// Optimizer steps completed.
        step: u64,
        /// The run directory holding the checkpoint.
        dir: PathBuf,
    },
    /// Training diverged or stopped improving.
    #[error("training stopped: {0}")]
    NotConverging(String),
    /// The simulator rejected a request.
    #[error(transparent)]
    Sim(#[from] mpn_sim::SimError),
    /// The instruction generator or the dataset failed.
    #[error(transparent)]
    Data(#[from] mpn_data::DataError),
    /// Evaluation (or a figure of it) failed.
    #[error(transparent)]
    Eval(#[from] mpn_eval::EvalError),
    /// The DMP layer rejected its input.
    #[error(transparent)]
    Dmp(#[from] mpn_dmp::DmpError),
    /// Word vectors, tokenizer or sentence encoder failed.
    #[error(transparent)]
    Lang(#[from] mpn_lang::Error),
    /// The image encoder rejected its input or configuration.
    #[error(transparent)]
    Vision(#[from] mpn_vision::Error),
    /// The tensor library failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// Result alias for this crate.
pub type Result<T, E = TrainError> = std::result::Result<T, E>;

impl TrainError {
    /// An [`TrainError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        TrainError::Io {
            path: path.into(),
            source,
        }
    }

    /// A [`TrainError::Format`] for `path` and `field`.
    pub fn format(
        path: impl Into<PathBuf>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        TrainError::Format {
            path: path.into(),
            field: field.into(),
            message: message.into(),
        }
    }

    /// A [`TrainError::Corrupt`] for `path`.
    pub fn corrupt(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        TrainError::Corrupt {
            path: path.into(),
            message: message.into(),
        }
    }
}
