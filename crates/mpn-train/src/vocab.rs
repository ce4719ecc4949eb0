//! The language side of a run: which word vectors and tokenizer settings it uses, and the
//! loaded tokenizer + embedding matrix.

use candle_core::{Device, Tensor};
use mpn_lang::{Encoding, Glove, GloveSource, Tokenizer, TokenizerConfig};
use serde::{Deserialize, Serialize};

use crate::{Result, TrainError};

/// Serializable: rebuilds the exact tokenizer and embedding matrix of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LanguageSpec {
    /// Tokenizer settings (sentence length, lowercasing, `<unk>` vector).
    #[serde(default)]
    pub tokenizer: TokenizerConfig,
    /// Word vectors; `None` = the subset shipped in `assets/glove/` (kept relative, so a
    /// checkpoint works from any checkout).
    #[serde(default)]
    pub glove: Option<GloveSource>,
    /// The tokenizer's fingerprint at training time (vocabulary + settings); loading a
    /// checkpoint with different vectors is refused. Filled in by the trainer.
    #[serde(default)]
    pub fingerprint: Option<String>,
}

/// A loaded tokenizer with its word vectors.
pub struct Language {
    glove: Glove,
    tokenizer: Tokenizer,
}

impl Language {
    /// Loads the vectors and builds the tokenizer; checks the fingerprint if one is set.
    pub fn load(spec: &LanguageSpec) -> Result<Self> {
        let source = spec.glove.clone().unwrap_or_default();
        let glove = source.load().map_err(lang_err)?;
        let tokenizer = Tokenizer::new(&glove, &spec.tokenizer).map_err(lang_err)?;
        if let Some(expected) = &spec.fingerprint {
            if expected != tokenizer.fingerprint() {
                return Err(TrainError::InvalidArgument {
                    what: "language.fingerprint",
                    message: format!(
                        "the word vectors/tokenizer differ from the ones the checkpoint was trained with \
                         (expected {expected}, found {})",
                        tokenizer.fingerprint()
                    ),
                });
            }
        }
        Ok(Self { glove, tokenizer })
    }

    /// Encodes one sentence to `sentence_len` ids.
    pub fn encode(&self, sentence: &str) -> Result<Encoding> {
        self.tokenizer.encode(sentence).map_err(lang_err)
    }

    /// l_s.
    pub fn sentence_len(&self) -> usize {
        self.tokenizer.sentence_len()
    }

    /// The tokenizer's fingerprint.
    pub fn fingerprint(&self) -> String {
        self.tokenizer.fingerprint().to_string()
    }

    /// The frozen embedding matrix (vocab, l_w), rows in token-id order.
    pub fn embeddings(&self) -> Result<Tensor> {
        self.tokenizer
            .embedding_matrix(&self.glove, &Device::Cpu)
            .map_err(lang_err)
    }
}

fn lang_err(e: mpn_lang::Error) -> TrainError {
    TrainError::Lang(e)
}
