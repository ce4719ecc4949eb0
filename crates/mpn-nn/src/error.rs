//! The crate's error type.

/// Everything that can go wrong in `mpn-nn`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A tensor operation failed inside candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),

    /// A dropout probability outside `[0, 1)` (or NaN).
    #[error("dropout probability {p} is not in [0, 1)")]
    Probability {
        /// The probability that was given.
        p: f32,
    },

    /// A mask of `elements` values cannot be split into the `groups` equal blocks of a
    /// grouped [`crate::DropoutRng`].
    #[error("a dropout mask of {elements} values does not split into {groups} equal groups")]
    Groups {
        /// Values in the mask.
        elements: usize,
        /// Streams of the RNG.
        groups: usize,
    },

    /// A thread panicked while drawing from the [`crate::DropoutRng`]; its state is
    /// unknown until [`crate::DropoutRng::reseed`].
    #[error("the dropout RNG was poisoned by a panic; reseed it")]
    Poisoned,
}

/// `Result` with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
