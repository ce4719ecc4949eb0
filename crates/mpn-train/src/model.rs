//! The Multimodal Policy Network: sentence + image → task embedding → DMP weights and goal
//! → differentiable rollout.
//!
//! ```text
//! tokens (B, l_s) ─► n-gram CNN ─► e_s ─┐
//! image (B, 3, H, W) ───────────────────┴─► residual encoder ─► e ─► ReLU(W_G e + b_G) ─► h
//! h ─► dropout ─► f_G (MLP) ─► Θ (B, 7, K)      h ─► dropout ─► f_H (MLP) ─► g (B, 7)
//! (start y0, g, Θ) ─► mpn-dmp rollout ─► trajectory (B, T, 7)
//! ```
//!
//! Everything works in *normalized* joint space (per-DOF mean/std of the training
//! demonstrations, [`JointNorm`]): a DMP is equivariant to per-DOF affine maps, so rolling
//! out in normalized space and mapping back is exact, and the loss is well scaled across
//! joints and the gripper.

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::VarBuilder;
use mpn_dmp::{Dmp, DmpConfig, DmpParams};
use mpn_lang::{NgramCnn, NgramCnnConfig, SentenceEncoder};
use mpn_nn::Linear;
use mpn_nn::{DropoutRng, SeededDropout};
use mpn_vision::{ImageEncoder, ResidualEncoder, ResidualEncoderConfig};
use serde::{Deserialize, Serialize};

use crate::{Result, TrainError};

/// Number of controlled channels: 6 joints and the gripper.
pub const DOFS: usize = 7;

/// The DMP the network drives.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpSpec {
    /// Basis functions per DOF (K).
    pub basis: usize,
    /// Samples per trajectory (T), equal to the demonstrations'.
    pub steps: usize,
    /// Sample period, seconds.
    pub dt: f64,
}

impl DmpSpec {
    /// The `mpn-dmp` configuration (Ijspeert defaults, τ = (T − 1)·dt).
    pub fn dmp_config(&self) -> DmpConfig {
        DmpConfig::new(DOFS, self.basis, self.steps, self.dt)
    }
}

/// Per-DOF affine normalization of joint values: `n = (q − mean) / std`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointNorm {
    /// Per-DOF mean.
    pub mean: [f32; DOFS],
    /// Per-DOF standard deviation (> 0).
    pub std: [f32; DOFS],
}

impl JointNorm {
    /// The identity map.
    pub fn identity() -> Self {
        Self {
            mean: [0.0; DOFS],
            std: [1.0; DOFS],
        }
    }

    /// Statistics over rows of 7 channels (at least one row); a channel that never varies
    /// gets std 1.
    pub fn fit(rows: &[f32]) -> Self {
        let n = (rows.len() / DOFS).max(1) as f64;
        let mut mean = [0.0f64; DOFS];
        let mut sq = [0.0f64; DOFS];
        for row in rows.chunks_exact(DOFS) {
            for j in 0..DOFS {
                mean[j] += row[j] as f64;
                sq[j] += (row[j] as f64).powi(2);
            }
        }
        let mut out = Self::identity();
        for j in 0..DOFS {
            let m = mean[j] / n;
            let var = (sq[j] / n - m * m).max(0.0);
            out.mean[j] = m as f32;
            out.std[j] = if var.sqrt() > 1e-6 {
                var.sqrt() as f32
            } else {
                1.0
            };
        }
        out
    }

    /// Normalizes a (…, 7) tensor.
    pub fn normalize(&self, q: &Tensor) -> Result<Tensor> {
        let (m, s) = self.tensors(q.device(), q.dtype())?;
        Ok(q.broadcast_sub(&m)?.broadcast_div(&s)?)
    }

    /// Maps a normalized (…, 7) tensor back to joint values.
    pub fn denormalize(&self, n: &Tensor) -> Result<Tensor> {
        let (m, s) = self.tensors(n.device(), n.dtype())?;
        Ok(n.broadcast_mul(&s)?.broadcast_add(&m)?)
    }

    fn tensors(&self, dev: &Device, dtype: DType) -> Result<(Tensor, Tensor)> {
        Ok((
            Tensor::new(&self.mean, dev)?.to_dtype(dtype)?,
            Tensor::new(&self.std, dev)?.to_dtype(dtype)?,
        ))
    }
}

/// Everything needed to rebuild an MPN (weights excluded).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpnConfig {
    /// The sentence encoder.
    pub language: NgramCnnConfig,
    /// The image encoder (its `sentence_dim` must equal the sentence encoder's output).
    pub vision: ResidualEncoderConfig,
    /// Width of the shared perceptron h = ReLU(W_G e + b_G).
    pub hidden: usize,
    /// Hidden width of the two heads f_G (weights) and f_H (goal).
    pub head_hidden: usize,
    /// Dropout on h and inside the heads; on at training time and for MC sampling.
    pub dropout: f32,
    /// Dropout on the sentence embedding e_s before it conditions the image encoder (0 =
    /// off, the paper's design). With it, MC passes also perturb *which* bowl the sentence
    /// selects, not only the heads.
    #[serde(default)]
    pub sentence_dropout: f32,
    /// Dropout on the task embedding e before the shared perceptron (0 = off).
    #[serde(default)]
    pub embedding_dropout: f32,
    /// The DMP the heads parameterize.
    pub dmp: DmpSpec,
    /// Θ = weight_scale · f_G(h): fitted DMP weights are O(100) in normalized space, so
    /// the network's outputs stay O(1).
    pub weight_scale: f64,
}

/// Largest accepted size of any single dimension in an [`MpnConfig`].
pub const MAX_DIM: usize = 1 << 16;
/// Largest accepted number of trainable parameters (1 GiB of f32 weights).
pub const MAX_PARAMETERS: u64 = 1 << 28;

impl MpnConfig {
    /// Trainable parameters (weights + biases) this configuration builds, as f64 so that
    /// no product of sizes can overflow.
    pub fn parameter_count(&self) -> f64 {
        let f = |n: usize| n as f64;
        let k = f(self.dmp.basis);
        let heads = (f(self.hidden) + 1.0) * f(self.head_hidden) * 2.0
            + (f(self.head_hidden) + 1.0) * (f(DOFS) * k + f(DOFS));
        let shared = (f(self.vision.out_dim) + 1.0) * f(self.hidden);
        self.language.parameter_count() + self.vision.parameter_count() + shared + heads
    }

    /// Checks sizes and cross-field consistency, naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &'static str, message: String| {
            Err(TrainError::InvalidArgument { what, message })
        };
        // Sizes first: a hostile config.json must be an error, not a terabyte allocation.
        let l = &self.language;
        let v = &self.vision;
        let mut fields = vec![
            ("hidden", self.hidden),
            ("head_hidden", self.head_hidden),
            ("dmp.basis", self.dmp.basis),
            ("language.embedding_dim", l.embedding_dim),
            ("language.filters", l.filters),
            ("language.out_dim", l.out_dim),
            ("vision.image_height", v.image_height),
            ("vision.image_width", v.image_width),
            ("vision.image_channels", v.image_channels),
            ("vision.sentence_dim", v.sentence_dim),
            ("vision.out_dim", v.out_dim),
        ];
        fields.extend(l.widths.iter().map(|&w| ("language.widths", w)));
        fields.extend(v.channels.iter().map(|&c| ("vision.channels", c)));
        for (what, n) in fields {
            if n > MAX_DIM {
                return bad(what, format!("{n} exceeds the limit of {MAX_DIM}"));
            }
        }
        let params = self.parameter_count();
        if params > MAX_PARAMETERS as f64 {
            return bad(
                "model",
                format!(
                    "the configuration has ≈ {params:.3e} parameters, more than the limit of {MAX_PARAMETERS}"
                ),
            );
        }
        if self.vision.sentence_dim != self.language.out_dim {
            return bad(
                "vision.sentence_dim",
                format!(
                    "{} must equal language.out_dim = {}",
                    self.vision.sentence_dim, self.language.out_dim
                ),
            );
        }
        if self.hidden == 0 || self.head_hidden == 0 {
            return bad("hidden", "hidden and head_hidden must be > 0".into());
        }
        for (what, p) in [
            ("dropout", self.dropout),
            ("sentence_dropout", self.sentence_dropout),
            ("embedding_dropout", self.embedding_dropout),
        ] {
            if !(0.0..1.0).contains(&p) {
                return bad(what, format!("{p} is not in [0, 1)"));
            }
        }
        if !(self.weight_scale.is_finite() && self.weight_scale > 0.0) {
            return bad(
                "weight_scale",
                format!("{} must be finite and > 0", self.weight_scale),
            );
        }
        self.dmp.dmp_config().validate()?;
        Ok(())
    }
}

/// One of the network's own dropouts (on h, in the heads, on e_s and e).
fn dropout(p: f32) -> Result<SeededDropout> {
    SeededDropout::new(p).map_err(nn_error)
}

/// `d` on `x`, masks from the model's stream when `train` is `Some`.
fn drop_t(d: &SeededDropout, x: &Tensor, train: Option<&DropoutRng>) -> Result<Tensor> {
    d.forward(x, train).map_err(nn_error)
}

/// A dropout failure as this crate's error (a poisoned stream reads as before the move to
/// `mpn-nn`: an invalid `dropout`).
fn nn_error(e: mpn_nn::Error) -> TrainError {
    match e {
        mpn_nn::Error::Candle(e) => TrainError::Candle(e),
        other => TrainError::InvalidArgument {
            what: "dropout",
            message: other.to_string(),
        },
    }
}

/// A two-layer perceptron with ReLU and dropout between the layers.
struct Mlp {
    l1: Linear,
    l2: Linear,
    dropout: SeededDropout,
}

impl Mlp {
    fn new(
        input: usize,
        hidden: usize,
        out: usize,
        dropout: SeededDropout,
        vb: VarBuilder<'_>,
    ) -> Result<Self> {
        Ok(Self {
            l1: Linear::new(input, hidden, vb.pp("l1"))?,
            l2: Linear::new(hidden, out, vb.pp("l2"))?,
            dropout,
        })
    }

    fn forward_t(&self, x: &Tensor, train: Option<&DropoutRng>) -> Result<Tensor> {
        let h = self.l1.forward(x)?.relu()?;
        let h = drop_t(&self.dropout, &h, train)?;
        Ok(self.l2.forward(&h)?)
    }
}

/// One batch of observations, already on the model's device.
pub struct MpnInput {
    /// Normalized images (B, 3, H, W), f32.
    pub images: Tensor,
    /// Token ids (B, l_s), u32.
    pub tokens: Tensor,
    /// Start joints in normalized space (B, 7), f32.
    pub start: Tensor,
}

/// What the network produces for a batch (normalized joint space).
pub struct MpnOutput {
    /// DMP weights Θ (B, 7, K).
    pub weights: Tensor,
    /// DMP goal g (B, 7).
    pub goal: Tensor,
    /// The rolled-out trajectory (B, T, 7).
    pub trajectory: Tensor,
}

/// The Multimodal Policy Network.
pub struct Mpn {
    cfg: MpnConfig,
    language: NgramCnn,
    vision: ResidualEncoder,
    shared: Linear,
    dropout: SeededDropout,
    sentence_dropout: SeededDropout,
    embedding_dropout: SeededDropout,
    weights_head: Mlp,
    goal_head: Mlp,
    dmp: Dmp,
    /// The one stream every dropout of the network (encoders included) draws its masks
    /// from, in the order of the forward pass.
    rng: DropoutRng,
}

impl Mpn {
    /// Builds the network under `vb` (weight names: `language.*`, `vision.*`, `shared`,
    /// `weights_head.l{1,2}`, `goal_head.l{1,2}`); `embeddings` (vocab, l_w) are the frozen
    /// word vectors the sentence encoder looks tokens up in.
    pub fn new(cfg: &MpnConfig, embeddings: Tensor, vb: VarBuilder<'_>) -> Result<Self> {
        cfg.validate()?;
        let language = NgramCnn::new(&cfg.language, embeddings, vb.pp("language"))?;
        let vision = ResidualEncoder::new(&cfg.vision, vb.pp("vision"))?;
        let shared = Linear::new(vision.out_dim(), cfg.hidden, vb.pp("shared"))?;
        let k = cfg.dmp.basis;
        let weights_head = Mlp::new(
            cfg.hidden,
            cfg.head_hidden,
            DOFS * k,
            dropout(cfg.dropout)?,
            vb.pp("weights_head"),
        )?;
        let goal_head = Mlp::new(
            cfg.hidden,
            cfg.head_hidden,
            DOFS,
            dropout(cfg.dropout)?,
            vb.pp("goal_head"),
        )?;
        let mut dmp = Dmp::new(cfg.dmp.dmp_config(), vb.device(), DType::F32)?;
        // Inputs are network outputs; finiteness is checked on the loss instead.
        dmp.set_check_finite(false);
        Ok(Self {
            cfg: cfg.clone(),
            language,
            vision,
            shared,
            dropout: dropout(cfg.dropout)?,
            sentence_dropout: dropout(cfg.sentence_dropout)?,
            embedding_dropout: dropout(cfg.embedding_dropout)?,
            weights_head,
            goal_head,
            dmp,
            rng: DropoutRng::new(0),
        })
    }

    /// Reseeds the dropout RNG: the trainer does so before every step and MC sampling
    /// before every batch, so stochastic passes are reproducible.
    pub fn reseed(&self, seed: u64) {
        self.rng.reseed(seed);
    }

    /// Splits the dropout RNG into one stream per block of rows (see
    /// [`mpn_nn::DropoutRng::reseed_groups`]): for a batch of `seeds.len()` stacked copies
    /// of the same observations, each copy's masks come from its own stream.
    pub fn reseed_groups(&self, seeds: &[u64]) {
        self.rng.reseed_groups(seeds);
    }

    /// The configuration.
    pub fn config(&self) -> &MpnConfig {
        &self.cfg
    }

    /// The DMP the heads drive.
    pub fn dmp(&self) -> &Dmp {
        &self.dmp
    }

    /// The shared hidden layer `h` after its dropout: encoders, task embedding, perceptron.
    fn hidden_t(&self, input: &MpnInput, train: bool) -> Result<Tensor> {
        let train = train.then_some(&self.rng);
        let e_s = self.language.encode_t(&input.tokens, train)?;
        self.hidden_from_sentence(&e_s, &input.images, train)
    }

    /// `hidden_t` from the sentence encoder's output `e_s` on.
    fn hidden_from_sentence(
        &self,
        e_s: &Tensor,
        images: &Tensor,
        train: Option<&DropoutRng>,
    ) -> Result<Tensor> {
        let e_s = drop_t(&self.sentence_dropout, e_s, train)?;
        let e = self.vision.encode_t(images, &e_s, train)?;
        let e = drop_t(&self.embedding_dropout, &e, train)?;
        let h = self.shared.forward(&e)?.relu()?;
        drop_t(&self.dropout, &h, train)
    }

    /// Goals of stochastic passes (dropout on) over the observations of `input` stacked
    /// in the order `rows` (indices into its batch), what MC-dropout sampling runs; the same
    /// as [`Mpn::goal_t`] on the stacked input. Without dropout in the sentence encoder
    /// (which then draws no masks) its output is the same for every copy of an observation,
    /// so it runs once per observation instead of once per row.
    pub fn goal_stacked_t(&self, input: &MpnInput, rows: &Tensor) -> Result<Tensor> {
        let rng = Some(&self.rng);
        let e_s = if self.cfg.language.dropout == 0.0 {
            self.language
                .encode_t(&input.tokens, None)?
                .index_select(rows, 0)?
        } else {
            self.language
                .encode_t(&input.tokens.index_select(rows, 0)?, rng)?
        };
        let images = input.images.index_select(rows, 0)?;
        let h = self.hidden_from_sentence(&e_s, &images, rng)?;
        self.goal_head.forward_t(&h, rng)
    }

    /// DMP parameters only (no rollout). `train` turns dropout on (training and MC passes),
    /// every mask drawn from the model's seeded stream (see [`Mpn::reseed`]).
    pub fn params_t(&self, input: &MpnInput, train: bool) -> Result<(Tensor, Tensor)> {
        let b = input.images.dims().first().copied().unwrap_or(0);
        let h = self.hidden_t(input, train)?;
        let train = train.then_some(&self.rng);
        let weights =
            (self
                .weights_head
                .forward_t(&h, train)?
                .reshape((b, DOFS, self.cfg.dmp.basis))?
                * self.cfg.weight_scale)?;
        let goal = self.goal_head.forward_t(&h, train)?;
        Ok((weights, goal))
    }

    /// The goal head only, the weights head skipped, over `input` as given (MC-dropout
    /// sampling over stacked copies uses [`Mpn::goal_stacked_t`]).
    pub fn goal_t(&self, input: &MpnInput, train: bool) -> Result<Tensor> {
        let h = self.hidden_t(input, train)?;
        self.goal_head.forward_t(&h, train.then_some(&self.rng))
    }

    /// Full forward pass: parameters and the rolled-out trajectory.
    pub fn forward_t(&self, input: &MpnInput, train: bool) -> Result<MpnOutput> {
        let (weights, goal) = self.params_t(input, train)?;
        let trajectory = self.dmp.rollout(&DmpParams::new(
            input.start.clone(),
            goal.clone(),
            weights.clone(),
        ))?;
        Ok(MpnOutput {
            weights,
            goal,
            trajectory,
        })
    }
}
