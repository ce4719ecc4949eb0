//! The language side of a run: which word vectors and tokenizer settings it uses, and the
//! loaded tokenizer, embedding matrix and typo corrector.

use std::path::PathBuf;

use candle_core::{Device, Tensor};
use mpn_lang::{
    ground, ColourMetric, Corrector, Encoding, Glove, GloveSource, GroundedLexicon, Grounding,
    Tokenizer, TokenizerConfig,
};
use serde::{Deserialize, Serialize};

use crate::{Result, TrainError};

/// Which word vectors the sentence encoder reads.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Vectors {
    /// Frozen GloVe 6B 50d (the paper's design).
    #[default]
    Glove,
    /// GloVe concatenated with grounded features from public lexicons (colour in CIELAB and
    /// its similarity to the bowl colours, size polarity, shape class; `mpn_lang::grounded`).
    Grounded,
}

/// Settings of the grounded features.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundedSpec {
    /// Multiplier of the grounded part (GloVe vectors have norm ≈ 5).
    #[serde(default = "default_scale")]
    pub scale: f32,
    /// Lexicon directory; `None` = the shipped `assets/lexicon/` (kept relative, so a
    /// checkpoint works from any checkout).
    #[serde(default)]
    pub lexicon: Option<PathBuf>,
    /// `language.grounded.colour`: whether lightness counts when a colour word is compared
    /// with the bowls' colours. The default, `full`, is what checkpoints written before
    /// this setting existed were trained with; the presets say `chromatic`.
    #[serde(default)]
    pub colour: ColourMetric,
}

fn default_scale() -> f32 {
    4.0
}

fn yes() -> bool {
    true
}

impl Default for GroundedSpec {
    fn default() -> Self {
        GroundedSpec {
            scale: default_scale(),
            lexicon: None,
            colour: ColourMetric::Full,
        }
    }
}

/// Serializable: rebuilds the exact tokenizer and embedding matrix of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LanguageSpec {
    /// Tokenizer settings (sentence length, lowercasing, `<unk>` vector).
    #[serde(default)]
    pub tokenizer: TokenizerConfig,
    /// Word vectors; `None` = the subset shipped in `assets/glove/` (kept relative, so a
    /// checkpoint works from any checkout).
    #[serde(default)]
    pub glove: Option<GloveSource>,
    /// Plain GloVe or GloVe ⊕ grounded features.
    #[serde(default)]
    pub vectors: Vectors,
    /// Settings of the grounded features (used when `vectors = "grounded"`).
    #[serde(default)]
    pub grounded: GroundedSpec,
    /// Read an unknown word within a small edit distance of a vocabulary word as that word
    /// (`pinkk` → `pink`; ties go to the task's words). Real words are never changed.
    #[serde(default = "yes")]
    pub correct_typos: bool,
    /// The tokenizer's fingerprint at training time (vocabulary + settings); loading a
    /// checkpoint with different vectors is refused. Filled in by the trainer.
    #[serde(default)]
    pub fingerprint: Option<String>,
}

impl Default for LanguageSpec {
    fn default() -> Self {
        LanguageSpec {
            tokenizer: TokenizerConfig::default(),
            glove: None,
            vectors: Vectors::Glove,
            grounded: GroundedSpec::default(),
            correct_typos: true,
            fingerprint: None,
        }
    }
}

impl LanguageSpec {
    /// Dimension of the word vectors this spec builds (what `model.language.embedding_dim`
    /// must be), without loading them: GloVe's plus the grounded features'.
    pub fn grounded_extra_dim(&self) -> usize {
        match self.vectors {
            Vectors::Glove => 0,
            Vectors::Grounded => mpn_lexicon::grounded_dim(mpn_sim::Color::ALL.len()),
        }
    }
}

/// The generator's colour, size and shape words.
fn feature_words() -> Vec<String> {
    use mpn_data::instruct::{color_words, shape_words, size_words};
    use mpn_sim::{Color, Shape, Size};
    let mut w: Vec<String> = Vec::new();
    for c in Color::ALL {
        w.extend(color_words(c).words().map(str::to_string));
    }
    for s in Size::ALL {
        w.extend(size_words(s).words().map(str::to_string));
    }
    for s in Shape::ALL {
        w.extend(shape_words(s).words().map(str::to_string));
    }
    w
}

/// The colours the grounded similarities are measured to: the bowls', in `Color::ALL` order.
fn bowl_anchors() -> Vec<[u8; 3]> {
    mpn_sim::Color::ALL.iter().map(|c| c.rgb()).collect()
}

/// A loaded tokenizer with its word vectors and corrector.
pub struct Language {
    glove: Glove,
    tokenizer: Tokenizer,
    corrector: Option<Corrector>,
    lexicon: GroundedLexicon,
}

impl Language {
    /// Loads the vectors (grounding them if asked) and builds the tokenizer and corrector;
    /// checks the fingerprint if one is set.
    pub fn load(spec: &LanguageSpec) -> Result<Self> {
        let source = spec.glove.clone().unwrap_or_default();
        let glove = source.load().map_err(lang_err)?;
        let dir = spec
            .grounded
            .lexicon
            .clone()
            .unwrap_or_else(GroundedLexicon::default_asset_dir);
        let lexicon = GroundedLexicon::load(&dir).map_err(|e| lang_err(e.into()))?;
        let glove = match spec.vectors {
            Vectors::Glove => glove,
            Vectors::Grounded => ground(
                &glove,
                &lexicon,
                &Grounding {
                    anchors: bowl_anchors(),
                    scale: spec.grounded.scale,
                    metric: spec.grounded.colour,
                },
            )
            .map_err(lang_err)?,
        };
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
        let corrector = spec.correct_typos.then(|| {
            // Ties go to the generator's bowl-feature words first (a typo in "the rde bowl"
            // is more likely `red` than `and`, "grean" more likely `green` than the
            // lexicon's `great`), then to the rest of the grounded lexicon, then to the
            // generator's other words.
            let lexicon_words: Vec<String> = lexicon.words().map(str::to_string).collect();
            let others: Vec<String> = mpn_data::instruct::vocabulary().into_iter().collect();
            Corrector::with_tiers(
                glove.words().iter().cloned(),
                [feature_words(), lexicon_words, others],
            )
        });
        Ok(Self {
            glove,
            tokenizer,
            corrector,
            lexicon,
        })
    }

    /// Encodes one sentence to `sentence_len` ids, correcting typos if the spec says so.
    pub fn encode(&self, sentence: &str) -> Result<Encoding> {
        self.tokenizer
            .encode_with(sentence, self.corrector.as_ref())
            .map_err(lang_err)
    }

    /// l_s.
    pub fn sentence_len(&self) -> usize {
        self.tokenizer.sentence_len()
    }

    /// The tokenizer's fingerprint.
    pub fn fingerprint(&self) -> String {
        self.tokenizer.fingerprint().to_string()
    }

    /// Whether `word` (lowercase) has an id of its own.
    pub fn knows(&self, word: &str) -> bool {
        self.tokenizer.token_to_id(word).is_some()
    }

    /// The grounded lexicon (loaded for every spec: it also guides typo correction).
    pub fn lexicon(&self) -> &GroundedLexicon {
        &self.lexicon
    }

    /// The word vectors (grounded ones when the spec asks for them).
    pub fn vectors(&self) -> &Glove {
        &self.glove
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
