//! The sentence-conditioned residual image encoder.

use crate::conv::{conv2d_fused, residual_trunk, BlockWeights, ConvInput, ConvOptions, TrunkBlock};
use crate::{Error, Result};
use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;
use mpn_nn::Linear;
use mpn_nn::{DropoutRng, SeededDropout};
use serde::{Deserialize, Serialize};

/// Encodes an image, conditioned on a sentence embedding, into a task embedding.
pub trait ImageEncoder {
    /// `image`: `(B, C, H, W)` f32, already normalised (see [`crate::normalize_batch_hwc_u8`]);
    /// `sentence`: `(B, e_s)` sentence embedding. Returns the task embedding `(B, E)` with
    /// `E = self.out_dim()`. `train = Some(rng)` is training mode: dropout is on and draws
    /// its masks from `rng` (the caller's seeded stream, so runs are reproducible); `None`
    /// is evaluation.
    fn encode_t(
        &self,
        image: &Tensor,
        sentence: &Tensor,
        train: Option<&DropoutRng>,
    ) -> Result<Tensor>;

    /// `E`, the width of the task embedding.
    fn out_dim(&self) -> usize;
}

/// A pointwise activation function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `max(x, 0)`.
    Relu,
    /// `tanh(x)`, in `(−1, 1)` like the normalised image ([`mpn_nn::tanh`]: candle's
    /// values, vectorised).
    Tanh,
    /// `1 / (1 + e^{−x})`.
    Sigmoid,
    /// `x`.
    Identity,
}

impl Activation {
    /// Applies the activation.
    pub fn apply(self, xs: &Tensor) -> candle_core::Result<Tensor> {
        match self {
            Self::Relu => xs.relu(),
            Self::Tanh => mpn_nn::tanh(xs),
            Self::Sigmoid => candle_nn::ops::sigmoid(xs),
            Self::Identity => Ok(xs.clone()),
        }
    }
}

/// How the last feature map becomes a vector before the output layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pooling {
    /// Flatten `(C, h, w)` to `C·h·w` features: keeps *where* things are.
    Flatten,
    /// Spatial soft-argmax (Levine et al. 2016): per channel, a softmax over the `h × w`
    /// positions and the expected image coordinates (x, y ∈ [−1, 1]) under it, plus the
    /// channel's spatial mean: `3·C` features that say *where* each feature is strongest
    /// with few weights, so the head generalizes over positions instead of memorizing them.
    SpatialSoftmax,
    /// Average over `h × w`: `C` features, translation invariant.
    GlobalAvg,
}

/// Configuration of [`ResidualEncoder`]. The presets ([`ResidualEncoderConfig::preset`]) are
/// the `[model.vision]` tables of `assets/configs/{tiny,quick,paper}.toml` (a test in
/// `mpn-train` keeps them equal).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResidualEncoderConfig {
    /// Image height `H`.
    pub image_height: usize,
    /// Image width `W`.
    pub image_width: usize,
    /// Image channels (3 for RGB); the sentence map adds one more.
    pub image_channels: usize,
    /// Width `e_s` of the sentence embedding.
    pub sentence_dim: usize,
    /// Output channels of each residual block (one block per entry; each halves `H`, `W`).
    pub channels: Vec<usize>,
    /// Width `E` of the task embedding.
    pub out_dim: usize,
    /// Feature pooling before the output layer.
    pub pooling: Pooling,
    /// Dropout probability on the pooled features, training only (`0 ≤ p < 1`).
    pub dropout: f32,
    /// Activation of the sentence perceptron that produces the `H × W` map.
    pub sentence_activation: Activation,
    /// Also condition every block on the sentence by FiLM (Perez et al. 2018): after block
    /// `i`, `x ← x·(1 + γᵢ) + βᵢ` with `(γᵢ, βᵢ) = Linear(e_s)` per channel. An addition to
    /// the paper's sentence channel that lets the sentence select features directly.
    #[serde(default)]
    pub film: bool,
    /// Feed the sentence as a 4th image channel (the paper's design). `false` removes the
    /// channel (and its `sentence_map` weights): the sentence then reaches the encoder only
    /// through FiLM, or not at all — the "without the sentence channel" ablation.
    #[serde(default = "default_true")]
    pub sentence_channel: bool,
}

fn default_true() -> bool {
    true
}

impl ResidualEncoderConfig {
    /// `tiny.toml`: 64×64 RGB, `e_s` 16, channels 8/16/16, `E` 32, flatten pooling, tanh
    /// sentence map, no FiLM, no dropout.
    pub fn tiny() -> Self {
        Self {
            image_height: 64,
            image_width: 64,
            image_channels: 3,
            sentence_dim: 16,
            channels: vec![8, 16, 16],
            out_dim: 32,
            pooling: Pooling::Flatten,
            dropout: 0.0,
            sentence_activation: Activation::Tanh,
            film: false,
            sentence_channel: true,
        }
    }

    /// `quick.toml`: the same encoder as [`ResidualEncoderConfig::paper`] (the two presets
    /// differ only in training).
    pub fn quick() -> Self {
        Self::paper()
    }

    /// `paper.toml`: 96×96 RGB, `e_s` 32, channels 16/32/64, `E` 128, spatial soft-argmax
    /// pooling, FiLM, otherwise as [`ResidualEncoderConfig::tiny`] (no dropout).
    pub fn paper() -> Self {
        Self {
            image_height: 96,
            image_width: 96,
            sentence_dim: 32,
            channels: vec![16, 32, 64],
            out_dim: 128,
            pooling: Pooling::SpatialSoftmax,
            film: true,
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

    /// Spatial size `(h, w)` of the last feature map: each block maps `n` to `⌈n / 2⌉`.
    pub fn feature_size(&self) -> (usize, usize) {
        let mut hw = (self.image_height, self.image_width);
        for _ in &self.channels {
            hw = (hw.0.div_ceil(2), hw.1.div_ceil(2));
        }
        hw
    }

    /// Number of features entering the output layer.
    pub fn pooled_dim(&self) -> usize {
        let c = self.channels.last().copied().unwrap_or(0);
        match self.pooling {
            Pooling::Flatten => {
                let (h, w) = self.feature_size();
                c * h * w
            }
            Pooling::GlobalAvg => c,
            Pooling::SpatialSoftmax => 3 * c,
        }
    }

    /// Trainable parameters (weights + biases) [`ResidualEncoder::new`] creates for this
    /// configuration, as f64 so that no product of sizes can overflow, whatever the
    /// configuration (exact below 2⁵³).
    pub fn parameter_count(&self) -> f64 {
        let f = |n: usize| n as f64;
        let e_s = f(self.sentence_dim);
        let mut count = 0.0;
        let mut c_in = f(self.image_channels);
        if self.sentence_channel {
            count += (e_s + 1.0) * f(self.image_height) * f(self.image_width);
            c_in += 1.0;
        }
        for &c in &self.channels {
            let c = f(c);
            // conv1 (3×3), conv2 (3×3) and the shortcut (1×1), each with a bias.
            count += c * (9.0 * c_in + 1.0) + c * (9.0 * c + 1.0) + c * (c_in + 1.0);
            if self.film {
                count += 2.0 * c * (e_s + 1.0);
            }
            c_in = c;
        }
        let c_last = self.channels.last().map_or(0.0, |&c| f(c));
        let pooled = match self.pooling {
            Pooling::Flatten => {
                let (h, w) = self.feature_size();
                c_last * f(h) * f(w)
            }
            Pooling::GlobalAvg => c_last,
            Pooling::SpatialSoftmax => 3.0 * c_last,
        };
        count + (pooled + 1.0) * f(self.out_dim)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: String| Err(Error::InvalidConfig { field, reason });
        if self.image_height == 0 || self.image_width == 0 {
            return bad("image_height/image_width", "must be positive".into());
        }
        if self.image_channels == 0 {
            return bad("image_channels", "must be positive".into());
        }
        if self.sentence_dim == 0 {
            return bad("sentence_dim", "must be positive".into());
        }
        if self.channels.is_empty() || self.channels.contains(&0) {
            return bad(
                "channels",
                format!("need ≥ 1 block, all positive: {:?}", self.channels),
            );
        }
        if self.out_dim == 0 {
            return bad("out_dim", "must be positive".into());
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

/// A convolution layer (weight `(C_out, C_in, k, k)` + bias `(C_out,)`, candle_nn's names and
/// initialisation) running on the fast [`conv2d_fused`].
#[derive(Debug, Clone)]
pub struct FastConv2d {
    weight: Tensor,
    bias: Tensor,
    stride: usize,
    padding: usize,
}

impl FastConv2d {
    /// Creates `weight` (Kaiming normal) and `bias` (uniform ±1/√C_in) under `vb`.
    pub fn new(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
        vb: VarBuilder<'_>,
    ) -> Result<Self> {
        let weight = vb.get_with_hints(
            (c_out, c_in, kernel, kernel),
            "weight",
            candle_nn::init::DEFAULT_KAIMING_NORMAL,
        )?;
        let bound = 1.0 / (c_in as f64).sqrt();
        let bias = vb.get_with_hints(
            c_out,
            "bias",
            candle_nn::Init::Uniform {
                lo: -bound,
                up: bound,
            },
        )?;
        Ok(Self {
            weight,
            bias,
            stride,
            padding,
        })
    }

    /// `[relu](conv(x) + bias)`, `x` `(B, C_in, H, W)`.
    pub fn forward(&self, x: &Tensor, relu: bool) -> Result<Tensor> {
        let opt = ConvOptions {
            stride: self.stride,
            padding: self.padding,
            relu,
        };
        Ok(conv2d_fused(x, &self.weight, Some(&self.bias), opt)?)
    }

    /// The weight `(C_out, C_in, k, k)`.
    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// The bias `(C_out,)`.
    pub fn bias(&self) -> &Tensor {
        &self.bias
    }

    /// This layer applied to `x`, as one input of [`crate::conv::conv2d_sum`] (without its bias).
    pub fn input<'a>(&'a self, x: &'a Tensor) -> ConvInput<'a> {
        ConvInput {
            x,
            w: &self.weight,
            stride: self.stride,
            padding: self.padding,
        }
    }
}

/// One residual block: `y = relu(conv2(relu(conv1(x))) + shortcut(x))`, `conv1` 3×3 stride 2,
/// `conv2` 3×3 stride 1, `shortcut` 1×1 stride 2 (all padded to keep `⌈n/2⌉`).
#[derive(Debug, Clone)]
struct ResidualBlock {
    conv1: FastConv2d,
    conv2: FastConv2d,
    shortcut: FastConv2d,
}

impl ResidualBlock {
    fn new(c_in: usize, c_out: usize, vb: VarBuilder<'_>) -> Result<Self> {
        Ok(Self {
            conv1: FastConv2d::new(c_in, c_out, 3, 2, 1, vb.pp("conv1"))?,
            conv2: FastConv2d::new(c_out, c_out, 3, 1, 1, vb.pp("conv2"))?,
            shortcut: FastConv2d::new(c_in, c_out, 1, 2, 0, vb.pp("shortcut"))?,
        })
    }

    /// The block's weights, for [`residual_trunk`]: `x` `(B, C_in, h, w)` →
    /// `(B, C_out, ⌈h/2⌉, ⌈w/2⌉)`.
    fn weights(&self) -> BlockWeights<'_> {
        BlockWeights {
            w1: self.conv1.weight(),
            b1: self.conv1.bias(),
            w2: self.conv2.weight(),
            b2: self.conv2.bias(),
            ws: self.shortcut.weight(),
            bs: self.shortcut.bias(),
        }
    }
}

/// The residual image encoder (see the crate docs for the architecture and shapes).
///
/// Weight names under its `VarBuilder`: `sentence_map.{weight,bias}`,
/// `blocks.{i}.{conv1,conv2,shortcut}.{weight,bias}` for `i = 0..channels.len()`,
/// `head.{weight,bias}`.
#[derive(Debug, Clone)]
pub struct ResidualEncoder {
    cfg: ResidualEncoderConfig,
    sentence_map: Option<Linear>,
    blocks: Vec<ResidualBlock>,
    film: Vec<Linear>,
    dropout: SeededDropout,
    head: Linear,
}

impl ResidualEncoder {
    /// Builds the encoder, creating (or loading) its weights under `vb`.
    pub fn new(cfg: &ResidualEncoderConfig, vb: VarBuilder<'_>) -> Result<Self> {
        cfg.validate()?;
        let hw = cfg.image_height * cfg.image_width;
        let sentence_map = if cfg.sentence_channel {
            Some(Linear::new(cfg.sentence_dim, hw, vb.pp("sentence_map"))?)
        } else {
            None
        };
        let mut c_in = cfg.image_channels + usize::from(cfg.sentence_channel);
        let mut blocks = Vec::with_capacity(cfg.channels.len());
        let mut film = Vec::new();
        for (i, &c) in cfg.channels.iter().enumerate() {
            blocks.push(ResidualBlock::new(c_in, c, vb.pp("blocks").pp(i))?);
            if cfg.film {
                film.push(Linear::new(cfg.sentence_dim, 2 * c, vb.pp("film").pp(i))?);
            }
            c_in = c;
        }
        let head = Linear::new(cfg.pooled_dim(), cfg.out_dim, vb.pp("head"))?;
        Ok(Self {
            cfg: cfg.clone(),
            sentence_map,
            blocks,
            film,
            dropout: SeededDropout::new(cfg.dropout)?,
            head,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ResidualEncoderConfig {
        &self.cfg
    }

    /// The pooled features `(B, pooled_dim)` before dropout and the output layer.
    pub fn features(&self, image: &Tensor, sentence: &Tensor) -> Result<Tensor> {
        let c = &self.cfg;
        let (h, w) = (c.image_height, c.image_width);
        let dims = image.dims();
        if dims.len() != 4 || dims[1..] != [c.image_channels, h, w] {
            return Err(Error::Shape {
                what: "image",
                expected: format!("(B, {}, {h}, {w})", c.image_channels),
                got: dims.to_vec(),
            });
        }
        let b = dims[0];
        if sentence.dims() != [b, c.sentence_dim] {
            return Err(Error::Shape {
                what: "sentence",
                expected: format!("({b}, {})", c.sentence_dim),
                got: sentence.dims().to_vec(),
            });
        }
        // Sentence → one H×W map, stacked as the last input channel (inside the first
        // block's op, which reads the image as a constant front).
        let (front, x) = match &self.sentence_map {
            Some(m) => {
                let map = c
                    .sentence_activation
                    .apply(&m.forward(sentence)?)?
                    .reshape((b, 1, h, w))?;
                (Some(image), map)
            }
            None => (None, image.clone()),
        };
        // FiLM rows [γ | β] (B, 2C) per block, applied inside the blocks' op.
        let films = (self.film.iter())
            .map(|f| f.forward(sentence))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let blocks: Vec<TrunkBlock<'_>> = (self.blocks.iter().enumerate())
            .map(|(i, block)| TrunkBlock {
                weights: block.weights(),
                film: films.get(i),
            })
            .collect();
        let x = residual_trunk(front, &x, &blocks)?;
        // x: (B, C_last, h', w')
        let feats = match c.pooling {
            Pooling::Flatten => x.flatten_from(1)?,
            Pooling::GlobalAvg => x.mean((2, 3))?,
            Pooling::SpatialSoftmax => mpn_nn::spatial_soft_argmax(&x)?,
        };
        Ok(feats)
    }
}

impl ImageEncoder for ResidualEncoder {
    fn encode_t(
        &self,
        image: &Tensor,
        sentence: &Tensor,
        train: Option<&DropoutRng>,
    ) -> Result<Tensor> {
        let f = self
            .dropout
            .forward(&self.features(image, sentence)?, train)?;
        Ok(self.head.forward(&f)?)
    }

    fn out_dim(&self) -> usize {
        self.cfg.out_dim
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_sizes() {
        for name in ["tiny", "quick", "paper"] {
            let c = ResidualEncoderConfig::preset(name).unwrap();
            c.validate().unwrap();
        }
        assert!(ResidualEncoderConfig::preset("huge").is_none());
        let q = ResidualEncoderConfig::quick();
        assert_eq!(q.feature_size(), (12, 12));
        assert_eq!(q.pooled_dim(), 3 * 64);
        let mut odd = ResidualEncoderConfig::tiny();
        assert_eq!(odd.pooled_dim(), 16 * 8 * 8);
        odd.image_height = 33;
        assert_eq!(odd.feature_size(), (5, 8));
        odd.dropout = 1.0;
        assert!(odd.validate().is_err());
    }

    #[test]
    fn config_serde_round_trip() {
        let c = ResidualEncoderConfig::paper();
        let s = serde_json::to_string(&c).unwrap();
        let back: ResidualEncoderConfig = serde_json::from_str(&s).unwrap();
        assert_eq!(c, back);
    }
}
