//! The `SentenceEncoder` seam and the n-gram CNN sentence encoder.

use crate::{Error, Result};
use candle_core::{DType, Module, Tensor};
use candle_nn::VarBuilder;
use mpn_nn::Linear;
use mpn_nn::{DropoutRng, SeededDropout};
use serde::{Deserialize, Serialize};

/// Token ids → sentence embedding.
pub trait SentenceEncoder {
    /// `ids`: `(B, l_s)` u32 token ids (see [`crate::Tokenizer`]). Returns the sentence
    /// embedding `(B, e_s)` with `e_s = self.dim()`. `train = Some(rng)` is training mode:
    /// dropout is on and draws its masks from `rng` (the caller's seeded stream, so runs
    /// are reproducible); `None` is evaluation.
    fn encode_t(&self, ids: &Tensor, train: Option<&DropoutRng>) -> Result<Tensor>;

    /// `e_s`, the width of the sentence embedding.
    fn dim(&self) -> usize;
}

/// Activation of the output perceptron.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `max(x, 0)`.
    Relu,
    /// `tanh(x)` ([`mpn_nn::tanh`]: candle's values, vectorised).
    Tanh,
    /// `x`.
    Identity,
}

impl Activation {
    /// Applies the activation.
    pub fn apply(self, xs: &Tensor) -> candle_core::Result<Tensor> {
        match self {
            Self::Relu => xs.relu(),
            Self::Tanh => mpn_nn::tanh(xs),
            Self::Identity => Ok(xs.clone()),
        }
    }
}

/// Configuration of [`NgramCnn`]. The presets ([`NgramCnnConfig::preset`]) are the
/// `[model.language]` tables of `assets/configs/{tiny,quick,paper}.toml` (a test in
/// `mpn-train` keeps them equal).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NgramCnnConfig {
    /// Sentence length `l_s` (must equal the tokenizer's).
    pub sentence_len: usize,
    /// Word-vector width `l_w` (50 for the shipped GloVe subset).
    pub embedding_dim: usize,
    /// Filter widths `n`: each filter spans `n` consecutive words × the full `l_w`.
    pub widths: Vec<usize>,
    /// Filters per width.
    pub filters: usize,
    /// Width `e_s` of the sentence embedding.
    pub out_dim: usize,
    /// Dropout probability on the pooled features, training only (`0 ≤ p < 1`).
    pub dropout: f32,
    /// Activation of the output perceptron.
    pub activation: Activation,
}

impl NgramCnnConfig {
    /// `tiny.toml`: `l_s` 32, 62-d vectors (GloVe 50-d + 12 grounded features), widths 1–4
    /// with 16 filters each, `e_s` 16, tanh, no dropout.
    pub fn tiny() -> Self {
        Self {
            sentence_len: 32,
            embedding_dim: 62,
            widths: vec![1, 2, 3, 4],
            filters: 16,
            out_dim: 16,
            dropout: 0.0,
            activation: Activation::Tanh,
        }
    }

    /// `quick.toml`: the same encoder as [`NgramCnnConfig::paper`] (the two presets differ
    /// only in training).
    pub fn quick() -> Self {
        Self::paper()
    }

    /// `paper.toml`: 32 filters per width, `e_s` 32, otherwise as
    /// [`NgramCnnConfig::tiny`] (tanh, no dropout).
    pub fn paper() -> Self {
        Self {
            filters: 32,
            out_dim: 32,
            ..Self::tiny()
        }
    }

    /// The named preset `tiny`, `quick` or `paper`.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "tiny" => Some(Self::tiny()),
            "quick" => Some(Self::quick()),
            "paper" => Some(Self::paper()),
            _ => None,
        }
    }

    /// Width of the pooled feature vector, `filters · widths.len()`.
    pub fn pooled_dim(&self) -> usize {
        self.filters * self.widths.len()
    }

    /// Trainable parameters (weights + biases) [`NgramCnn::new`] creates for this
    /// configuration (the frozen embeddings are none of them), as f64 so that no product of
    /// sizes can overflow, whatever the configuration (exact below 2⁵³).
    pub fn parameter_count(&self) -> f64 {
        let f = |n: usize| n as f64;
        let banks: f64 = self
            .widths
            .iter()
            .map(|&n| f(self.filters) * (f(n) * f(self.embedding_dim) + 1.0))
            .sum();
        banks + (f(self.filters) * f(self.widths.len()) + 1.0) * f(self.out_dim)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: String| Err(Error::InvalidConfig { field, reason });
        if self.sentence_len == 0 || self.embedding_dim == 0 {
            return bad("sentence_len/embedding_dim", "must be positive".into());
        }
        if self.widths.is_empty() || self.widths.contains(&0) {
            return bad(
                "widths",
                format!("need ≥ 1 positive width: {:?}", self.widths),
            );
        }
        if let Some(n) = self.widths.iter().find(|n| **n > self.sentence_len) {
            return bad(
                "widths",
                format!("width {n} exceeds sentence_len {}", self.sentence_len),
            );
        }
        let mut sorted = self.widths.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if sorted.len() != self.widths.len() {
            return bad("widths", format!("repeated width in {:?}", self.widths));
        }
        if self.filters == 0 || self.out_dim == 0 {
            return bad("filters/out_dim", "must be positive".into());
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad(
                "dropout",
                format!("must be in [0, 1), got {}", self.dropout),
            );
        }
        Ok(())
    }
}

/// One bank of `filters` convolutions of width `n`: weight `(filters, n, l_w)`, bias.
#[derive(Debug, Clone)]
struct NgramBank {
    n: usize,
    /// `(filters, n·l_w)`: the weight as the windows' linear layer.
    weight: Tensor,
    bias: Tensor,
}

/// The n-gram CNN sentence encoder (see the crate docs for shapes).
///
/// Weight names under its `VarBuilder`: `ngram{n}.weight` `(filters, n, l_w)` and
/// `ngram{n}.bias` `(filters,)` for each width `n`, `proj.weight` `(e_s, filters·|widths|)`,
/// `proj.bias` `(e_s,)`. The embedding matrix is *not* a variable: it is passed in and
/// detached, so it is neither trained nor saved with the weights.
#[derive(Debug, Clone)]
pub struct NgramCnn {
    cfg: NgramCnnConfig,
    embeddings: Tensor,
    banks: Vec<NgramBank>,
    dropout: SeededDropout,
    proj: Linear,
}

impl NgramCnn {
    /// Builds the encoder over the frozen `embeddings` `(vocab, l_w)` (e.g.
    /// [`crate::Tokenizer::embedding_matrix`]), creating or loading its weights under `vb`.
    pub fn new(cfg: &NgramCnnConfig, embeddings: Tensor, vb: VarBuilder<'_>) -> Result<Self> {
        cfg.validate()?;
        let dims = embeddings.dims();
        if dims.len() != 2 || dims[1] != cfg.embedding_dim || dims[0] == 0 {
            return Err(Error::Shape {
                what: "embeddings",
                expected: format!("(vocab, {})", cfg.embedding_dim),
                got: dims.to_vec(),
            });
        }
        let embeddings = embeddings
            .detach()
            .to_dtype(vb.dtype())?
            .to_device(vb.device())?;
        let mut banks = Vec::with_capacity(cfg.widths.len());
        for &n in &cfg.widths {
            let vb = vb.pp(format!("ngram{n}"));
            let fan_in = n * cfg.embedding_dim;
            let w = vb.get_with_hints(
                (cfg.filters, n, cfg.embedding_dim),
                "weight",
                candle_nn::init::DEFAULT_KAIMING_NORMAL,
            )?;
            let bound = 1.0 / (fan_in as f64).sqrt();
            let bias = vb.get_with_hints(
                cfg.filters,
                "bias",
                candle_nn::Init::Uniform {
                    lo: -bound,
                    up: bound,
                },
            )?;
            banks.push(NgramBank {
                n,
                weight: w.reshape((cfg.filters, fan_in))?,
                bias,
            });
        }
        let proj = Linear::new(cfg.pooled_dim(), cfg.out_dim, vb.pp("proj"))?;
        Ok(Self {
            cfg: cfg.clone(),
            embeddings,
            banks,
            dropout: SeededDropout::new(cfg.dropout)?,
            proj,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &NgramCnnConfig {
        &self.cfg
    }

    /// The frozen embedding matrix `(vocab, l_w)`.
    pub fn embeddings(&self) -> &Tensor {
        &self.embeddings
    }

    /// The sentence matrix `(B, l_s, l_w)` of the ids (frozen: no gradient).
    pub fn sentence_matrix(&self, ids: &Tensor) -> Result<Tensor> {
        let l = self.cfg.sentence_len;
        let dims = ids.dims();
        let ok_dtype = matches!(ids.dtype(), DType::U32 | DType::U8 | DType::I64);
        if dims.len() != 2 || dims[1] != l || !ok_dtype {
            return Err(Error::Shape {
                what: "ids",
                expected: format!("(B, {l}) of u32, got {:?}", ids.dtype()),
                got: dims.to_vec(),
            });
        }
        let b = dims[0];
        let vocab = self.embeddings.dim(0)?;
        let flat = ids.flatten_all()?.to_dtype(DType::U32)?;
        if let Some(&id) = flat
            .to_vec1::<u32>()?
            .iter()
            .find(|&&id| id as usize >= vocab)
        {
            return Err(Error::TokenId {
                id,
                vocab_size: vocab,
            });
        }
        Ok(self
            .embeddings
            .index_select(&flat.to_device(self.embeddings.device())?, 0)?
            .reshape((b, l, self.cfg.embedding_dim))?)
    }

    /// The pooled n-gram features `(B, filters·|widths|)`, before dropout and the perceptron.
    pub fn features(&self, ids: &Tensor) -> Result<Tensor> {
        let x = self.sentence_matrix(ids)?; // (B, l_s, l_w)
        let (b, l, d) = x.dims3()?;
        let mut pooled = Vec::with_capacity(self.banks.len());
        for bank in &self.banks {
            let t = l - bank.n + 1;
            // Windows of n consecutive word vectors, flattened word-major: (B·t, n·l_w), as
            // one gather of whole rows (a `cat` of `n` shifted views copies element-wise).
            let rows: Vec<u32> = (0..b)
                .flat_map(|bi| (0..t).flat_map(move |i| (0..bank.n).map(move |k| bi * l + i + k)))
                .map(|r| r as u32)
                .collect();
            let rows = Tensor::from_vec(rows, b * t * bank.n, x.device())?;
            let windows = x
                .reshape((b * l, d))?
                .index_select(&rows, 0)?
                .reshape((b * t, bank.n * d))?;
            let y = mpn_nn::linear(&windows, &bank.weight, &bank.bias)?.reshape((
                b,
                t,
                self.cfg.filters,
            ))?;
            pooled.push(mpn_nn::relu_max(&y)?); // ReLU, max over time: (B, filters)
        }
        Ok(Tensor::cat(&pooled, 1)?)
    }
}

impl SentenceEncoder for NgramCnn {
    fn encode_t(&self, ids: &Tensor, train: Option<&DropoutRng>) -> Result<Tensor> {
        let f = self.dropout.forward(&self.features(ids)?, train)?;
        Ok(self.cfg.activation.apply(&self.proj.forward(&f)?)?)
    }

    fn dim(&self) -> usize {
        self.cfg.out_dim
    }
}

/// The evaluation pass ([`SentenceEncoder::encode_t`] without dropout) with candle's error
/// type. candle's blanket `ModuleT` over it ignores its `train` flag: training mode needs a
/// [`DropoutRng`], so it goes through `encode_t`.
impl Module for NgramCnn {
    fn forward(&self, ids: &Tensor) -> candle_core::Result<Tensor> {
        self.encode_t(ids, None).map_err(|e| match e {
            Error::Candle(e) => e,
            other => candle_core::Error::Msg(other.to_string()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate() {
        for name in ["tiny", "quick", "paper"] {
            NgramCnnConfig::preset(name).unwrap().validate().unwrap();
        }
        assert!(NgramCnnConfig::preset("x").is_none());
        let mut c = NgramCnnConfig::tiny();
        c.widths = vec![c.sentence_len + 1];
        assert!(c.validate().is_err());
        c.widths = vec![2, 2];
        assert!(c.validate().is_err());
        c.widths = vec![1];
        c.dropout = -0.1;
        assert!(c.validate().is_err());
    }

    #[test]
    fn serde_round_trip() {
        let c = NgramCnnConfig::paper();
        let back: NgramCnnConfig =
            serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(c, back);
    }
}
