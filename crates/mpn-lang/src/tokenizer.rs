//! Word-level tokenizer over the GloVe vocabulary, built with the `tokenizers` crate.

use crate::glove::Glove;
use crate::spell::Corrector;
use crate::{Error, Result};
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use tokenizers::models::wordlevel::WordLevel;
use tokenizers::normalizers::{BertNormalizer, Lowercase, Sequence as NormSeq, NFKC};
use tokenizers::pre_tokenizers::punctuation::Punctuation;
use tokenizers::pre_tokenizers::sequence::Sequence as PreSeq;
use tokenizers::pre_tokenizers::whitespace::WhitespaceSplit;
use tokenizers::{
    NormalizerWrapper, PaddingDirection, PaddingParams, PaddingStrategy, PreTokenizerWrapper,
    SplitDelimiterBehavior, TruncationDirection, TruncationParams, TruncationStrategy,
};

/// Longest accepted sentence in bytes; longer input is an [`Error::SentenceTooLong`]
/// (instructions are a few dozen bytes; this only bounds the tokenizer's memory).
pub const MAX_SENTENCE_BYTES: usize = 1 << 20;

/// Largest accepted [`TokenizerConfig::sentence_len`]: every encoding allocates exactly
/// `sentence_len` ids, so a setting read from a hostile `config.json` must not ask for
/// terabytes (instructions are about 15 tokens).
pub const MAX_SENTENCE_LEN: usize = 1 << 16;

/// The vector given to `<unk>` (unknown words) in the embedding matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum UnkVector {
    /// All zeros, like `<pad>`: an unknown word contributes nothing (the default).
    #[default]
    Zero,
    /// The mean of all vectors of the loaded vocabulary (depends on the vocabulary: the
    /// subset's mean differs from the full GloVe's).
    Mean,
}

/// Serialisable tokenizer settings; together with the [`crate::GloveSource`] they rebuild the
/// exact tokenizer of a checkpoint.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TokenizerConfig {
    /// Sentence length `l_s`: every encoding has exactly this many ids (truncated or padded
    /// with `<pad>` on the right).
    pub sentence_len: usize,
    /// Lowercase the input (GloVe 6B is lowercase).
    #[serde(default = "yes")]
    pub lowercase: bool,
    /// Vector of `<unk>`.
    #[serde(default)]
    pub unk_vector: UnkVector,
}

fn yes() -> bool {
    true
}

impl Default for TokenizerConfig {
    fn default() -> Self {
        Self {
            sentence_len: 15,
            lowercase: true,
            unk_vector: UnkVector::Zero,
        }
    }
}

/// One encoded sentence.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Encoding {
    /// Exactly `sentence_len` token ids: the sentence's tokens (at most `sentence_len`), then `<pad>`.
    pub ids: Vec<u32>,
    /// The words (as written in the input) that became `<unk>`, in order, within the kept
    /// `sentence_len` tokens.
    pub unknown_words: Vec<String>,
    /// Whether tokens beyond `sentence_len` were dropped.
    pub truncated: bool,
    /// The dropped tokens (as written in the input), in order: what a sentence longer than
    /// `sentence_len` loses.
    pub dropped_words: Vec<String>,
    /// Unknown words read as a vocabulary word by [`Tokenizer::encode_with`]'s corrector
    /// (they are not in `unknown_words`).
    pub corrections: Vec<crate::spell::Correction>,
    /// Number of real (non-pad) tokens kept, `≤ sentence_len`; 0 for empty input.
    pub n_tokens: usize,
}

/// Word-level tokenizer: `NFKC → control-character removal → [lowercase]` normalisation,
/// whitespace + punctuation pre-tokenisation (each punctuation character is its own token),
/// then a vocabulary lookup. Ids: `0 = <pad>`, `1 = <unk>`, `2 + i` = the `i`-th distinct
/// GloVe word (words spelled `<pad>`/`<unk>` in the vectors are dropped).
#[derive(Debug, Clone)]
pub struct Tokenizer {
    inner: tokenizers::Tokenizer,
    /// The same pipeline without truncation and padding: counts the tokens of full windows.
    untruncated: tokenizers::Tokenizer,
    cfg: TokenizerConfig,
    /// Token id → word (index 0/1: the special tokens).
    vocab: Vec<String>,
    fingerprint: String,
}

impl Tokenizer {
    /// The padding token.
    pub const PAD: &'static str = "<pad>";
    /// The unknown-word token.
    pub const UNK: &'static str = "<unk>";
    /// Id of [`Self::PAD`].
    pub const PAD_ID: u32 = 0;
    /// Id of [`Self::UNK`].
    pub const UNK_ID: u32 = 1;

    /// Builds the tokenizer over `glove`'s vocabulary. Errors: `sentence_len` outside
    /// `1..=`[`MAX_SENTENCE_LEN`] ([`Error::InvalidConfig`]).
    pub fn new(glove: &Glove, cfg: &TokenizerConfig) -> Result<Self> {
        if cfg.sentence_len == 0 || cfg.sentence_len > MAX_SENTENCE_LEN {
            return Err(Error::InvalidConfig {
                field: "sentence_len",
                reason: format!("{} must be in 1..={MAX_SENTENCE_LEN}", cfg.sentence_len),
            });
        }
        let mut vocab: Vec<String> = vec![Self::PAD.into(), Self::UNK.into()];
        vocab.extend(
            glove
                .words()
                .iter()
                .filter(|w| *w != Self::PAD && *w != Self::UNK)
                .cloned(),
        );
        if vocab.len() > u32::MAX as usize {
            return Err(Error::Vectors("vocabulary exceeds u32 ids".into()));
        }
        let model = WordLevel::builder()
            .vocab(
                vocab
                    .iter()
                    .enumerate()
                    .map(|(i, w)| (w.clone(), i as u32))
                    .collect(),
            )
            .unk_token(Self::UNK.into())
            .build()
            .map_err(|e| Error::Tokenizer(e.to_string()))?;
        let mut norms: Vec<NormalizerWrapper> = vec![
            NFKC.into(),
            // clean_text: drop control characters, map every whitespace to ' '.
            BertNormalizer::new(true, false, Some(false), false).into(),
        ];
        if cfg.lowercase {
            norms.push(Lowercase.into());
        }
        let pre: Vec<PreTokenizerWrapper> = vec![
            WhitespaceSplit.into(),
            Punctuation::new(SplitDelimiterBehavior::Isolated).into(),
        ];
        let mut untruncated = tokenizers::Tokenizer::new(model);
        untruncated
            .with_normalizer(Some(NormSeq::new(norms)))
            .map_err(|e| Error::Tokenizer(e.to_string()))?
            .with_pre_tokenizer(Some(PreSeq::new(pre)));
        let mut inner = untruncated.clone();
        inner
            .with_truncation(Some(TruncationParams {
                direction: TruncationDirection::Right,
                max_length: cfg.sentence_len,
                strategy: TruncationStrategy::LongestFirst,
                stride: 0,
            }))
            .map_err(|e| Error::Tokenizer(e.to_string()))?
            .with_padding(Some(PaddingParams {
                strategy: PaddingStrategy::Fixed(cfg.sentence_len),
                direction: PaddingDirection::Right,
                pad_to_multiple_of: None,
                pad_id: Self::PAD_ID,
                pad_type_id: 0,
                pad_token: Self::PAD.into(),
            }));
        Ok(Self {
            inner,
            untruncated,
            cfg: cfg.clone(),
            vocab,
            fingerprint: glove.fingerprint(),
        })
    }

    /// Encodes one sentence into exactly `sentence_len` ids.
    ///
    /// Never panics. Fallbacks: empty, whitespace-only or control-character-only input →
    /// all `<pad>` (`n_tokens == 0`); unknown words, emoji, other scripts → `<unk>` (listed
    /// in `unknown_words`); more than `sentence_len` tokens → the first `sentence_len`
    /// (`truncated == true`). Errors: input over [`MAX_SENTENCE_BYTES`]
    /// ([`Error::SentenceTooLong`]) or a failure inside `tokenizers` ([`Error::Tokenizer`]).
    pub fn encode(&self, sentence: &str) -> Result<Encoding> {
        self.encode_with(sentence, None)
    }

    /// [`Self::encode`], reading each unknown word that `corrector` can correct as its
    /// correction (listed in [`Encoding::corrections`]).
    pub fn encode_with(&self, sentence: &str, corrector: Option<&Corrector>) -> Result<Encoding> {
        if sentence.len() > MAX_SENTENCE_BYTES {
            return Err(Error::SentenceTooLong {
                bytes: sentence.len(),
                limit: MAX_SENTENCE_BYTES,
            });
        }
        let run = |t: &tokenizers::Tokenizer| {
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| t.encode(sentence, false)))
                .map_err(|_| Error::Tokenizer(format!("panic while encoding {sentence:?}")))?
                .map_err(|e| Error::Tokenizer(e.to_string()))
        };
        let enc = run(&self.inner)?;
        let mut ids = enc.get_ids().to_vec();
        if ids.len() != self.cfg.sentence_len {
            return Err(Error::Tokenizer(format!(
                "expected {} ids, got {}",
                self.cfg.sentence_len,
                ids.len()
            )));
        }
        let n_tokens = enc.get_attention_mask().iter().filter(|m| **m != 0).count();
        let written = |(a, b): (usize, usize)| {
            sentence
                .get(a..b)
                .map_or_else(|| Self::UNK.to_owned(), str::to_owned)
        };
        let mut unknown_words = Vec::new();
        let mut corrections = Vec::new();
        for (id, &span) in ids.iter_mut().zip(enc.get_offsets()).take(n_tokens) {
            if *id != Self::UNK_ID {
                continue;
            }
            let word = written(span);
            let key = if self.cfg.lowercase {
                word.to_lowercase()
            } else {
                word.clone()
            };
            let fixed = corrector
                .and_then(|c| c.correct(&key))
                .and_then(|to| self.token_to_id(&to).map(|t| (to, t)));
            match fixed {
                Some((to, t)) => {
                    *id = t;
                    corrections.push(crate::spell::Correction { from: key, to });
                }
                None => unknown_words.push(word),
            }
        }
        // A full window may have been cut: the untruncated pipeline has the rest.
        let mut dropped_words = Vec::new();
        if n_tokens == self.cfg.sentence_len {
            let full = run(&self.untruncated)?;
            dropped_words = full
                .get_offsets()
                .iter()
                .skip(self.cfg.sentence_len)
                .map(|&span| written(span))
                .collect();
        }
        Ok(Encoding {
            ids,
            unknown_words,
            truncated: !dropped_words.is_empty(),
            dropped_words,
            corrections,
            n_tokens,
        })
    }

    /// [`Self::encode`] for each sentence.
    pub fn encode_batch<S: AsRef<str>>(&self, sentences: &[S]) -> Result<Vec<Encoding>> {
        sentences.iter().map(|s| self.encode(s.as_ref())).collect()
    }

    /// Encodes a batch into a `(B, sentence_len)` u32 id tensor on `device` (plus the encodings).
    pub fn encode_batch_tensor<S: AsRef<str>>(
        &self,
        sentences: &[S],
        device: &Device,
    ) -> Result<(Tensor, Vec<Encoding>)> {
        let encs = self.encode_batch(sentences)?;
        let flat: Vec<u32> = encs.iter().flat_map(|e| e.ids.iter().copied()).collect();
        let t = Tensor::from_vec(flat, (encs.len(), self.cfg.sentence_len), device)?;
        Ok((t, encs))
    }

    /// The words of `ids`, space-separated, skipping `<pad>` (`<unk>` stays `<unk>`; ids
    /// outside the vocabulary become `<unk>` too). For in-vocabulary lowercase text,
    /// `decode(encode(s).ids) == s` up to whitespace and punctuation spacing.
    pub fn decode(&self, ids: &[u32]) -> String {
        ids.iter()
            .filter(|id| **id != Self::PAD_ID)
            .map(|&id| self.id_to_token(id).unwrap_or(Self::UNK))
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// Id of a (normalised) word.
    pub fn token_to_id(&self, word: &str) -> Option<u32> {
        self.inner.token_to_id(word)
    }

    /// Word of an id.
    pub fn id_to_token(&self, id: u32) -> Option<&str> {
        self.vocab.get(id as usize).map(String::as_str)
    }

    /// Number of ids, `2 +` distinct GloVe words (rows of the embedding matrix).
    pub fn vocab_size(&self) -> usize {
        self.vocab.len()
    }

    /// Sentence length `l_s`.
    pub fn sentence_len(&self) -> usize {
        self.cfg.sentence_len
    }

    /// The settings.
    pub fn config(&self) -> &TokenizerConfig {
        &self.cfg
    }

    /// [`Glove::fingerprint`] of the vocabulary it was built from.
    pub fn fingerprint(&self) -> &str {
        &self.fingerprint
    }

    /// The underlying `tokenizers` tokenizer (e.g. to save it as `tokenizer.json`).
    pub fn inner(&self) -> &tokenizers::Tokenizer {
        &self.inner
    }

    /// The embedding matrix `(vocab_size, dim)` f32 for this tokenizer's ids, a plain tensor
    /// (not a variable: it stays frozen): row 0 (`<pad>`) zeros, row 1 (`<unk>`) per
    /// [`TokenizerConfig::unk_vector`], then the GloVe vectors. `glove` must be the vocabulary
    /// the tokenizer was built from ([`Error::VocabMismatch`] otherwise).
    pub fn embedding_matrix(&self, glove: &Glove, device: &Device) -> Result<Tensor> {
        if glove.fingerprint() != self.fingerprint {
            return Err(Error::VocabMismatch {
                expected: self.fingerprint.clone(),
                found: glove.fingerprint(),
            });
        }
        let d = glove.dim();
        let mut m = vec![0f32; self.vocab.len() * d];
        if self.cfg.unk_vector == UnkVector::Mean {
            m[d..2 * d].copy_from_slice(&glove.mean_vector());
        }
        for (id, w) in self.vocab.iter().enumerate().skip(2) {
            let row = glove.vector(w).ok_or_else(|| Error::VocabMismatch {
                expected: self.fingerprint.clone(),
                found: format!("{} without {w:?}", glove.fingerprint()),
            })?;
            m[id * d..(id + 1) * d].copy_from_slice(row);
        }
        Ok(Tensor::from_vec(m, (self.vocab.len(), d), device)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> (Glove, Tokenizer) {
        let words = ["the", "red", "cube", "into", "bowl", ".", ",", "put"];
        let g = Glove::from_parts(
            words.iter().map(|w| (*w).to_owned()).collect(),
            (0..words.len() * 2).map(|i| i as f32).collect(),
            2,
        )
        .unwrap();
        let cfg = TokenizerConfig {
            sentence_len: 6,
            ..TokenizerConfig::default()
        };
        let t = Tokenizer::new(&g, &cfg).unwrap();
        (g, t)
    }

    #[test]
    fn ids_padding_and_specials() {
        let (_, t) = tiny();
        let e = t.encode("Put the RED cube.").unwrap();
        let id = |w| t.token_to_id(w).unwrap();
        assert_eq!(
            e.ids,
            vec![id("put"), id("the"), id("red"), id("cube"), id("."), 0]
        );
        assert_eq!((e.n_tokens, e.truncated), (5, false));
        assert!(e.unknown_words.is_empty());
        assert_eq!(t.token_to_id("<unk>"), Some(1));
        assert_eq!(t.vocab_size(), 10);
    }

    #[test]
    fn unknown_words_keep_their_spelling() {
        let (_, t) = tiny();
        let e = t.encode("put the Crimson block").unwrap();
        assert_eq!(e.unknown_words, vec!["Crimson", "block"]);
        assert_eq!(&e.ids[2..4], &[Tokenizer::UNK_ID, Tokenizer::UNK_ID]);
    }

    #[test]
    fn embedding_rows() {
        let (g, t) = tiny();
        let m = t
            .embedding_matrix(&g, &Device::Cpu)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        assert_eq!(m[0], vec![0., 0.]);
        assert_eq!(m[1], vec![0., 0.]);
        assert_eq!(m[2], g.vector("the").unwrap());
        let mean = Tokenizer::new(
            &g,
            &TokenizerConfig {
                unk_vector: UnkVector::Mean,
                ..TokenizerConfig::default()
            },
        )
        .unwrap()
        .embedding_matrix(&g, &Device::Cpu)
        .unwrap();
        assert_eq!(
            mean.get(1).unwrap().to_vec1::<f32>().unwrap(),
            g.mean_vector()
        );
        let other = Glove::from_parts(vec!["x".into()], vec![1., 2.], 2).unwrap();
        assert!(matches!(
            t.embedding_matrix(&other, &Device::Cpu),
            Err(Error::VocabMismatch { .. })
        ));
    }
}
