//! The one error type of `mpn-eval`.

use std::path::PathBuf;

/// Everything that can go wrong while evaluating a policy or writing its report.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// Reading or writing a file failed (or a figure could not be drawn into it).
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory involved.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// An argument or option is invalid.
    #[error("invalid `{what}`: {message}")]
    InvalidArgument {
        /// Which argument.
        what: &'static str,
        /// Why it is rejected.
        message: String,
    },
    /// The evaluation stopped at a batch boundary because a stop was requested (e.g.
    /// SIGTERM); nothing was written.
    #[error("interrupted: {message}")]
    Interrupted {
        /// What happened and how to continue.
        message: String,
    },
    /// The evaluated policy failed (its own error, kept as the source).
    #[error("policy: {0}")]
    Policy(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// The simulator rejected a request.
    #[error(transparent)]
    Sim(#[from] mpn_sim::SimError),
    /// The instruction generator or a data file failed.
    #[error(transparent)]
    Data(#[from] mpn_data::DataError),
}

/// Result alias for this crate.
pub type Result<T, E = EvalError> = std::result::Result<T, E>;

impl EvalError {
    /// An [`EvalError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        EvalError::Io {
            path: path.into(),
            source,
        }
    }

    /// An [`EvalError::Policy`] wrapping a policy's own error.
    pub fn policy(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        EvalError::Policy(Box::new(e))
    }
}
