//! The one error type of `mpn-dmp`.

/// Everything that can go wrong when configuring, rolling out or fitting a DMP.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DmpError {
    /// A configuration value is out of its valid range.
    #[error("invalid DMP config: `{field}` = {value} ({reason})")]
    InvalidConfig {
        /// Name of the offending `DmpConfig` field.
        field: &'static str,
        /// The value that was given, formatted.
        value: String,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A tensor does not have the shape the DMP expects.
    #[error("shape mismatch for `{what}`: expected {expected}, got {got:?}")]
    Shape {
        /// Which argument (e.g. `weights`, `demo`).
        what: &'static str,
        /// The expected shape, in words (e.g. `(B, D, K) = (4, 7, 25)`).
        expected: String,
        /// The shape that was given.
        got: Vec<usize>,
    },
    /// A parameter tensor contains NaN or infinite values.
    #[error("`{what}` contains non-finite values (NaN or ±inf)")]
    NonFinite {
        /// Which argument holds the non-finite values.
        what: &'static str,
    },
    /// The tensor's dtype is not a float type the DMP can integrate.
    #[error("unsupported dtype {dtype:?} for `{what}`: use f32 or f64")]
    DType {
        /// Which argument has the wrong dtype.
        what: &'static str,
        /// The dtype given.
        dtype: candle_core::DType,
    },
    /// An error from the tensor library.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// Result alias for this crate.
pub type Result<T, E = DmpError> = std::result::Result<T, E>;
