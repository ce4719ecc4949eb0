//! The crate's error type.

/// Everything that can go wrong in `mpn-vision`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A tensor operation failed inside candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),

    /// The seeded dropout failed (e.g. its RNG stream was poisoned by a panic).
    #[error(transparent)]
    Dropout(#[from] mpn_nn::Error),

    /// A tensor argument has the wrong shape.
    #[error("{what}: expected shape {expected}, got {got:?}")]
    Shape {
        /// Which argument.
        what: &'static str,
        /// The expected shape, in words (e.g. `(B, 3, 64, 64)`).
        expected: String,
        /// The shape that was passed.
        got: Vec<usize>,
    },

    /// A configuration value is out of range or inconsistent.
    #[error("invalid config: {field}: {reason}")]
    InvalidConfig {
        /// The offending field.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },

    /// A raw pixel buffer does not hold `height × width × channels` bytes.
    #[error(
        "image buffer {index}: expected {expected} bytes ({height}×{width}×{channels}), got {got}"
    )]
    PixelBuffer {
        /// Index of the image in the batch (0 for a single image).
        index: usize,
        /// Expected byte count.
        expected: usize,
        /// Actual byte count.
        got: usize,
        /// Image height.
        height: usize,
        /// Image width.
        width: usize,
        /// Channels per pixel.
        channels: usize,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
