//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in `mpn-lang`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },

    /// A line of a GloVe text file has the wrong number of vector components.
    #[error("{}:{line}: expected {expected} vector components, found {found}", path.display())]
    GloveDimension {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The dimension (given, or taken from the first line).
        expected: usize,
        /// Components found on this line.
        found: usize,
    },

    /// A line of a GloVe text file cannot be parsed (not UTF-8, a value that is not a finite
    /// number), or the file holds no vectors.
    #[error("{}:{line}: {reason}", path.display())]
    GloveParse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },

    /// A GloVe subset asset (safetensors + vocabulary) is malformed or inconsistent.
    #[error("GloVe asset {}: {reason}", path.display())]
    Asset {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },

    /// The grounded lexicon could not be read.
    #[error(transparent)]
    Lexicon(#[from] mpn_lexicon::LexiconError),

    /// Word vectors given in memory are inconsistent (e.g. `vectors.len() != words · dim`).
    #[error("invalid word vectors: {0}")]
    Vectors(String),

    /// A configuration value is out of range or inconsistent.
    #[error("invalid config: {field}: {reason}")]
    InvalidConfig {
        /// The offending field.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },

    /// The `tokenizers` crate reported an error (or panicked, which is caught).
    #[error("tokenizer: {0}")]
    Tokenizer(String),

    /// A sentence longer than [`crate::MAX_SENTENCE_BYTES`].
    #[error("sentence of {bytes} bytes exceeds the limit of {limit} bytes")]
    SentenceTooLong {
        /// Length of the sentence in bytes.
        bytes: usize,
        /// The limit.
        limit: usize,
    },

    /// An embedding matrix was requested from a different GloVe vocabulary than the one the
    /// tokenizer was built from.
    #[error("vocabulary mismatch: tokenizer built from {expected}, got {found}")]
    VocabMismatch {
        /// Fingerprint of the tokenizer's vocabulary.
        expected: String,
        /// Fingerprint (or description) of the other vocabulary.
        found: String,
    },

    /// A tensor argument has the wrong shape or dtype.
    #[error("{what}: expected {expected}, got shape {got:?}")]
    Shape {
        /// Which argument.
        what: &'static str,
        /// The expected shape and dtype, in words.
        expected: String,
        /// The shape that was passed.
        got: Vec<usize>,
    },

    /// A token id outside the embedding matrix.
    #[error("token id {id} out of range for a vocabulary of {vocab_size}")]
    TokenId {
        /// The id.
        id: u32,
        /// Number of rows of the embedding matrix.
        vocab_size: usize,
    },

    /// A tensor operation failed inside candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),

    /// The seeded dropout failed (e.g. its RNG stream was poisoned by a panic).
    #[error(transparent)]
    Dropout(#[from] mpn_nn::Error),
}

/// `Result` with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
