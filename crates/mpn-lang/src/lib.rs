//! Language: GloVe word vectors, a word-level tokenizer and the n-gram CNN sentence encoder.
//!
//! (Full crate docs below.)

mod encoder;
mod error;
mod glove;
mod tokenizer;

pub use encoder::{Activation, NgramCnn, NgramCnnConfig, SentenceEncoder};
pub use error::{Error, Result};
pub use glove::{Glove, GloveSource, SUBSET_TENSOR, SUBSET_VECTORS, SUBSET_VOCAB};
pub use tokenizer::{Encoding, Tokenizer, TokenizerConfig, UnkVector, MAX_SENTENCE_BYTES};
