//! Language: GloVe word vectors, a word-level tokenizer and the n-gram CNN sentence encoder.
//!
//! This crate turns an instruction such as *"put the red cube into the small bowl"* into a
//! sentence embedding `e_s`. It knows nothing of DMPs, the simulator or the task vocabulary.
//!
//! # Pipeline and shapes
//!
//! ```text
//! &str ──Tokenizer──▶ ids (B, l_s) u32 ──embedding lookup (frozen)──▶ S (B, l_s, l_w)
//!      ──n-gram convolutions, ReLU, max over time──▶ (B, F·|widths|)
//!      ──dropout (train only)──▶ Linear + activation ──▶ e_s (B, out_dim)
//! ```
//!
//! * [`Glove`] holds the word vectors: the shipped subset in `assets/glove/`
//!   ([`Glove::load_default`]: the 50,000 most frequent GloVe 6B words plus the instruction
//!   vocabulary, 50-d, stored as f16 and widened to f32) or any file in the standard text
//!   format `word v1 … vd` ([`Glove::load_text`], e.g. the full `glove.6B.300d.txt`); a line
//!   with the wrong dimension or a broken value is an error naming the file and the line.
//! * [`Tokenizer`] is a `tokenizers` `WordLevel` model over that vocabulary. Normalisation:
//!   NFKC, control characters removed and all whitespace mapped to a space, lowercase
//!   (configurable). Pre-tokenisation: split on whitespace, every punctuation character is
//!   its own token. Each sentence becomes exactly `l_s` ids ([`TokenizerConfig::sentence_len`],
//!   default 15): longer ones are truncated (`truncated`), shorter ones right-padded.
//! * [`NgramCnn`] implements [`SentenceEncoder`]. The sentence matrix `S` (`l_s × l_w`)
//!   is the lookup of the ids in the frozen embedding matrix (a plain tensor, detached, not
//!   in the `VarMap`: never trained, never saved). For each width `n` in
//!   [`NgramCnnConfig::widths`] (default 1, 2, 3, 4), `filters` convolutions of size
//!   `n × l_w` slide over the token axis (full embedding width, stride 1, no padding:
//!   `l_s − n + 1` positions, computed as one matmul over the stacked windows), followed by
//!   ReLU and a max over time. The `filters · |widths|` pooled features are concatenated,
//!   dropout is applied in training mode (masks from the caller's seeded
//!   [`mpn_nn::DropoutRng`]), and one perceptron (linear + [`Activation`], tanh in
//!   the presets) maps them to `e_s`. Weight names: `ngram{n}.weight` `(filters, n, l_w)`,
//!   `ngram{n}.bias`, `proj.weight` `(e_s, filters·|widths|)`, `proj.bias`.
//!
//! # Token ids and the unknown-token policy
//!
//! * id 0 = `<pad>`: its embedding row is all zeros. Padding fills the positions after the
//!   sentence; the CNN sees zero vectors there (max pooling is over all `l_s` positions).
//! * id 1 = `<unk>`: every word not in the vocabulary (misspellings, emoji, other scripts).
//!   Its row is **zero** by default ([`UnkVector::Zero`]: an unknown word carries no
//!   information, exactly like padding) or the mean of all vectors ([`UnkVector::Mean`]).
//!   [`Encoding::unknown_words`] lists them as written in the input, so callers can warn.
//! * ids 2… = the GloVe words in file order ([`Tokenizer::embedding_matrix`] builds the
//!   matching `(vocab, l_w)` matrix; a [`Glove::fingerprint`] guards against mixing
//!   vocabularies).
//!
//! Hostile input never panics: empty, whitespace-only or control-character-only sentences
//! give an all-`<pad>` encoding (`n_tokens == 0`); 10,000 words are truncated to `l_s`;
//! only input above [`MAX_SENTENCE_BYTES`] is rejected ([`Error::SentenceTooLong`]).
//!
//! # Checkpoints
//!
//! [`TokenizerConfig`] and [`GloveSource`] are serde types: store them next to the weights
//! and rebuild the identical tokenizer and embedding matrix from the asset path. Nothing is
//! downloaded at run time.
//!
//! ```no_run
//! use candle_core::{DType, Device};
//! use candle_nn::{VarBuilder, VarMap};
//! use mpn_lang::{Glove, NgramCnn, NgramCnnConfig, SentenceEncoder, Tokenizer, TokenizerConfig};
//!
//! # fn main() -> mpn_lang::Result<()> {
//! let dev = Device::Cpu;
//! let glove = Glove::load_default()?;
//! let tok = Tokenizer::new(&glove, &TokenizerConfig::default())?;
//! let (ids, _encodings) = tok.encode_batch_tensor(&["put the red cube into the bowl"], &dev)?;
//! let vm = VarMap::new();
//! let cnn = NgramCnn::new(
//!     &NgramCnnConfig::quick(),
//!     tok.embedding_matrix(&glove, &dev)?,
//!     VarBuilder::from_varmap(&vm, DType::F32, &dev),
//! )?;
//! let e_s = cnn.encode_t(&ids, None)?; // (1, 32): evaluation, no dropout
//! # Ok(()) }
//! ```

mod encoder;
mod error;
mod glove;
pub mod grounded;
pub mod spell;
mod tokenizer;

pub use encoder::{Activation, NgramCnn, NgramCnnConfig, SentenceEncoder};
pub use error::{Error, Result};
pub use glove::{Glove, GloveSource, SUBSET_TENSOR, SUBSET_VECTORS, SUBSET_VOCAB};
pub use grounded::ground;
pub use mpn_lexicon::{ColourMetric, GroundedLexicon, Grounding};
pub use spell::{Correction, Corrector};
pub use tokenizer::{
    Encoding, Tokenizer, TokenizerConfig, UnkVector, MAX_SENTENCE_BYTES, MAX_SENTENCE_LEN,
};
