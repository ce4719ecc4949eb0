//! The training loop: batches → MPN → rollout → loss → AdamW, with per-epoch crash-safe
//! checkpoints, exact resume, validation, divergence and plateau detection.
//!
//! A run directory holds (burn-style: parameters and hyperparameters in separate files):
//! - `config.json` — [`RunConfig`]: model, training hyperparameters, joint normalization,
//!   tokenizer settings and the dataset it was trained on; enough to rebuild the model;
//! - `model.safetensors` — the latest weights; `best/model.safetensors` — the best by
//!   validation loss;
//! - `optimizer.safetensors` + `state.json` — optimizer moments, step, epoch, best loss,
//!   for `--resume`;
//! - `metrics.jsonl` — one JSON line per epoch; `loss.png` — the loss curves.
//!
//! Every file is written to a temporary sibling and renamed, so a killed run leaves each
//! file either absent, the previous complete version, or the new complete version.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::atomic::{load_tensors, save_tensors_atomic, write_atomic};
use crate::model::{JointNorm, Mpn, MpnConfig, MpnInput, DOFS};
use crate::optim::{clip_grad_norm, lr_at, AdamW, AdamWConfig};
use crate::{Result, TrainError};

/// Training hyperparameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainParams {
    /// Passes over the training split.
    pub epochs: usize,
    /// Episodes per optimizer step.
    pub batch_size: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Linear warm-up steps.
    pub warmup_steps: u64,
    /// Final learning rate as a fraction of the peak (cosine decay).
    pub final_lr_fraction: f64,
    /// AdamW settings.
    pub adamw: AdamWConfig,
    /// Global gradient-norm clip (0 = off).
    pub grad_clip: f64,
    /// Seed of initialization, shuffling and dropout.
    pub seed: u64,
    /// Per-DOF weights of the trajectory MSE (6 joints, gripper).
    pub dof_weights: [f64; DOFS],
    /// Weight of the auxiliary goal loss ‖g − demo_T‖².
    pub goal_loss_weight: f64,
    /// Stop when validation loss has not improved for this many epochs (0 = never).
    pub patience: usize,
    /// Outlier exposure for the MC-dropout uncertainty (0 = off, the paper's training):
    /// this many episodes of every batch are also fed with a command naming a bowl kind
    /// absent from their scene ([`SplitData::invalid_tokens`]), twice, with independent
    /// dropout masks, and [`invalid_spread_hinge`] pushes the two predicted goals apart.
    /// These rows have no trajectory target and cost `2 ×` this many extra rows per step.
    #[serde(default)]
    pub invalid_per_batch: usize,
    /// Margin of the outlier-exposure hinge: the RMS difference (normalized joint space,
    /// six joints) that two dropout passes on an invalid command should reach. 0.25 in the
    /// shipped recipe: 0.5 gave a slightly higher AUROC but cost shape and six-bowl
    /// accuracy (`docs/RESULTS.md`).
    #[serde(default = "default_invalid_margin")]
    pub invalid_margin: f64,
    /// Weight of the outlier-exposure hinge in the total loss.
    #[serde(default = "default_invalid_weight")]
    pub invalid_weight: f64,
}

fn default_invalid_margin() -> f64 {
    0.25
}

fn default_invalid_weight() -> f64 {
    1.0
}

/// Everything a run directory's `config.json` records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// The network.
    pub model: MpnConfig,
    /// The optimization.
    pub train: TrainParams,
    /// Word vectors and tokenizer settings.
    #[serde(default)]
    pub language: crate::vocab::LanguageSpec,
    /// Joint normalization fitted on the training split (filled in by the trainer).
    #[serde(default = "JointNorm::identity")]
    pub joint_norm: JointNorm,
    /// The camera of the training data (filled in by the trainer from the manifest).
    #[serde(default)]
    pub camera: mpn_sim::CameraConfig,
    /// Where the training data came from (filled in by the trainer).
    #[serde(default)]
    pub data: Option<DataRef>,
}

/// Identity of the dataset a run was trained on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataRef {
    /// Dataset directory as given.
    pub dir: String,
    /// The dataset's own identity string (preset, seed, size).
    pub id: String,
}

impl RunConfig {
    /// Parses a TOML preset, applying `key=value` overrides (dotted paths, TOML values:
    /// `train.lr=3e-4`, `model.dropout=0.2`) before validation. Unknown fields are errors
    /// naming the field.
    pub fn from_toml(text: &str, source: &Path, overrides: &[String]) -> Result<Self> {
        let mut value: toml::Value =
            toml::from_str(text).map_err(|e| TrainError::format(source, "-", e.to_string()))?;
        for o in overrides {
            let (key, raw) = o
                .split_once('=')
                .ok_or_else(|| TrainError::InvalidArgument {
                    what: "--set",
                    message: format!("`{o}` is not key=value"),
                })?;
            set_path(&mut value, key.trim(), raw.trim(), source)?;
        }
        let cfg: RunConfig = value.try_into().map_err(|e: toml::de::Error| {
            TrainError::format(source, field_of(&e), e.to_string())
        })?;
        cfg.validate(source)?;
        Ok(cfg)
    }

    /// Range checks, naming the field.
    pub fn validate(&self, source: &Path) -> Result<()> {
        let t = &self.train;
        let bad = |field: &str, msg: String| Err(TrainError::format(source, field, msg));
        if t.epochs == 0 {
            return bad("train.epochs", "must be > 0".into());
        }
        if t.batch_size == 0 {
            return bad("train.batch_size", "must be > 0".into());
        }
        if !(t.lr.is_finite() && t.lr > 0.0) {
            return bad("train.lr", format!("{} must be finite and > 0", t.lr));
        }
        if !(0.0..=1.0).contains(&t.final_lr_fraction) {
            return bad("train.final_lr_fraction", "must be in [0, 1]".into());
        }
        if !(t.grad_clip.is_finite() && t.grad_clip >= 0.0) {
            return bad("train.grad_clip", "must be finite and >= 0".into());
        }
        if t.dof_weights.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
            return bad("train.dof_weights", "must be finite and >= 0".into());
        }
        if !(t.goal_loss_weight.is_finite() && t.goal_loss_weight >= 0.0) {
            return bad("train.goal_loss_weight", "must be finite and >= 0".into());
        }
        if t.invalid_per_batch > t.batch_size {
            return bad(
                "train.invalid_per_batch",
                format!(
                    "{} must be <= train.batch_size ({})",
                    t.invalid_per_batch, t.batch_size
                ),
            );
        }
        if !(t.invalid_margin.is_finite() && t.invalid_margin > 0.0) {
            return bad("train.invalid_margin", "must be finite and > 0".into());
        }
        if !(t.invalid_weight.is_finite() && t.invalid_weight >= 0.0) {
            return bad("train.invalid_weight", "must be finite and >= 0".into());
        }
        self.model
            .validate()
            .map_err(|e| TrainError::format(source, "model", e.to_string()))
    }
}

fn field_of(e: &toml::de::Error) -> String {
    // toml reports e.g. "unknown field `lrr`"; keep the message, the field is in it.
    let msg = e.message();
    msg.split('`').nth(1).unwrap_or("-").to_string()
}

fn set_path(root: &mut toml::Value, key: &str, raw: &str, source: &Path) -> Result<()> {
    let parsed: toml::Value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()));
    let mut cur = root;
    let parts: Vec<&str> = key.split('.').collect();
    for (i, p) in parts.iter().enumerate() {
        let table = cur.as_table_mut().ok_or_else(|| {
            TrainError::format(source, key, "path goes through a non-table value")
        })?;
        if i + 1 == parts.len() {
            if !table.contains_key(*p) {
                return Err(TrainError::format(source, key, "no such field to override"));
            }
            table.insert(p.to_string(), parsed);
            return Ok(());
        }
        cur = table
            .get_mut(*p)
            .ok_or_else(|| TrainError::format(source, key, "no such field to override"))?;
    }
    Ok(())
}

/// A training or validation split in memory, as the trainer consumes it.
pub struct SplitData {
    /// Images, N × H × W × 3, u8.
    pub images: Vec<u8>,
    /// Image height and width.
    pub hw: (usize, usize),
    /// Demonstrations, N × T × 7, raw joint values.
    pub joints: Vec<f32>,
    /// T.
    pub steps: usize,
    /// Token ids, N × l_s.
    pub tokens: Vec<u32>,
    /// Token ids of one invalid command per episode, N × l_s: a command naming a bowl kind
    /// absent from the episode's scene (train vocabulary), for outlier exposure
    /// ([`TrainParams::invalid_per_batch`]). Empty when the split has none.
    pub invalid_tokens: Vec<u32>,
    /// l_s.
    pub sentence_len: usize,
}

impl SplitData {
    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.joints.len() / (self.steps * DOFS).max(1)
    }

    /// Whether the split is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A batch's inputs and targets, on the device, in normalized joint space.
pub struct Batch {
    /// Network inputs.
    pub input: MpnInput,
    /// Normalized demonstrations (B, T, 7).
    pub target: Tensor,
    /// Outlier-exposure rows: `2k` inputs, the same `k` scenes with invalid commands
    /// twice (rows `i` and `k + i` are the same observation), or `None`.
    pub invalid: Option<MpnInput>,
}

/// Builds the batch of episodes `idx` from a split.
pub fn make_batch(
    data: &SplitData,
    idx: &[usize],
    norm: &JointNorm,
    dev: &Device,
) -> Result<Batch> {
    let (h, w) = data.hw;
    let (t, l) = (data.steps, data.sentence_len);
    let px = h * w * 3;
    let images: Vec<&[u8]> = idx
        .iter()
        .map(|&i| &data.images[i * px..(i + 1) * px])
        .collect();
    let mut joints = Vec::with_capacity(idx.len() * t * DOFS);
    let mut tokens = Vec::with_capacity(idx.len() * l);
    for &i in idx {
        joints.extend_from_slice(&data.joints[i * t * DOFS..(i + 1) * t * DOFS]);
        tokens.extend_from_slice(&data.tokens[i * l..(i + 1) * l]);
    }
    let b = idx.len();
    let images = mpn_vision::normalize_batch_hwc_u8(&images, h, w, 3, &Default::default(), dev)?;
    let target = norm.normalize(&Tensor::from_vec(joints, (b, t, DOFS), dev)?)?;
    let start = target.narrow(1, 0, 1)?.squeeze(1)?.contiguous()?;
    Ok(Batch {
        input: MpnInput {
            images,
            tokens: Tensor::from_vec(tokens, (b, l), dev)?,
            start,
        },
        target,
        invalid: None,
    })
}

/// [`make_batch`] plus outlier-exposure rows for the first `k` episodes of `idx` (see
/// [`Batch::invalid`]); `k = 0` is `make_batch`. Error when the split has no invalid
/// commands.
pub fn make_batch_with_invalid(
    data: &SplitData,
    idx: &[usize],
    k: usize,
    norm: &JointNorm,
    dev: &Device,
) -> Result<Batch> {
    let mut batch = make_batch(data, idx, norm, dev)?;
    let k = k.min(idx.len());
    if k == 0 {
        return Ok(batch);
    }
    let l = data.sentence_len;
    if data.invalid_tokens.len() != data.len() * l {
        return Err(TrainError::InvalidArgument {
            what: "train.invalid_per_batch",
            message: "the training split has no invalid commands to expose".into(),
        });
    }
    let rows: Vec<usize> = idx[..k].iter().chain(&idx[..k]).copied().collect();
    let mut tokens = Vec::with_capacity(rows.len() * l);
    for &i in &rows {
        tokens.extend_from_slice(&data.invalid_tokens[i * l..(i + 1) * l]);
    }
    let pick = Tensor::from_vec(
        (0..k as u32).chain(0..k as u32).collect::<Vec<u32>>(),
        2 * k,
        dev,
    )?;
    batch.invalid = Some(MpnInput {
        images: batch.input.images.index_select(&pick, 0)?,
        tokens: Tensor::from_vec(tokens, (2 * k, l), dev)?,
        start: batch.input.start.index_select(&pick, 0)?,
    });
    Ok(batch)
}

/// The outlier-exposure hinge on `2k` predicted goals (normalized space) of `k` invalid
/// observations seen twice with independent dropout masks (rows `i` and `k + i`):
/// `mean_i max(0, m² − d_i²)`, `d_i²` the mean squared difference of the six joint goals
/// between the two passes. Zero once every pair is `m` apart (RMS), so it only asks the
/// network to be unsure of invalid commands, not how.
pub fn invalid_spread_hinge(goals: &Tensor, margin: f64) -> Result<Tensor> {
    let k = goals.dims()[0] / 2;
    let a = goals.narrow(0, 0, k)?.narrow(1, 0, DOFS - 1)?;
    let b = goals.narrow(0, k, k)?.narrow(1, 0, DOFS - 1)?;
    let d2 = (a - b)?.sqr()?.mean(1)?;
    Ok(d2.neg()?.affine(1.0, margin * margin)?.relu()?.mean_all()?)
}

/// Loss terms of one batch.
pub struct LossTerms {
    /// The total (what is minimized).
    pub total: Tensor,
    /// Trajectory MSE (normalized space, DOF-weighted).
    pub trajectory: f64,
    /// Goal MSE.
    pub goal: f64,
    /// Outlier-exposure hinge ([`invalid_spread_hinge`], before its weight; 0 without).
    pub invalid: f64,
}

/// Forward pass and loss.
///
/// The trajectory term goes through [`mpn_dmp::Dmp::rollout_mse`], the fused rollout +
/// trajectory MSE (one autograd node, gradients of the DMP inputs computed directly); it
/// equals `trajectory_mse(forward_t(..).trajectory, target)` to float rounding (see the
/// `fused_loss_matches_the_unfused_rollout` test).
///
/// With outlier-exposure rows ([`Batch::invalid`]) they go through the same forward pass
/// (one batch, independent dropout masks per row) and [`invalid_spread_hinge`] ×
/// `invalid_weight` is added; with `train = false` (validation) they are ignored.
pub fn loss(model: &Mpn, batch: &Batch, p: &TrainParams, train: bool) -> Result<LossTerms> {
    let invalid = batch.invalid.as_ref().filter(|_| train);
    let (weights, goal_pred, invalid_goals) = match invalid {
        None => {
            let (w, g) = model.params_t(&batch.input, train)?;
            (w, g, None)
        }
        Some(inv) => {
            let b = batch.input.images.dims()[0];
            let n = inv.images.dims()[0];
            let all = MpnInput {
                images: Tensor::cat(&[&batch.input.images, &inv.images], 0)?,
                tokens: Tensor::cat(&[&batch.input.tokens, &inv.tokens], 0)?,
                start: Tensor::cat(&[&batch.input.start, &inv.start], 0)?,
            };
            let (w, g) = model.params_t(&all, train)?;
            (
                w.narrow(0, 0, b)?.contiguous()?,
                g.narrow(0, 0, b)?.contiguous()?,
                Some(g.narrow(0, b, n)?),
            )
        }
    };
    let params = mpn_dmp::DmpParams::new(batch.input.start.clone(), goal_pred.clone(), weights);
    let traj = model
        .dmp()
        .rollout_mse(&params, &batch.target, Some(&p.dof_weights))?;
    let mut terms = goal_and_total(traj, &goal_pred, batch, p)?;
    if let Some(g) = invalid_goals {
        let hinge = invalid_spread_hinge(&g, p.invalid_margin)?;
        terms.invalid = hinge.to_scalar::<f32>()? as f64;
        terms.total = (&terms.total + (hinge * p.invalid_weight)?)?;
    }
    Ok(terms)
}

/// Adds the goal term to a trajectory term.
fn goal_and_total(
    traj: Tensor,
    goal_pred: &Tensor,
    batch: &Batch,
    p: &TrainParams,
) -> Result<LossTerms> {
    let t = batch.target.dims()[1];
    let last = batch.target.narrow(1, t - 1, 1)?.squeeze(1)?;
    let goal = mpn_dmp::trajectory_mse(goal_pred, &last, Some(&p.dof_weights))?;
    let total = (&traj + (&goal * p.goal_loss_weight)?)?;
    Ok(LossTerms {
        trajectory: traj.to_scalar::<f32>()? as f64,
        goal: goal.to_scalar::<f32>()? as f64,
        invalid: 0.0,
        total,
    })
}

/// One line of `metrics.jsonl`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct EpochMetrics {
    /// 1-based epoch.
    pub epoch: usize,
    /// Optimizer steps so far.
    pub step: u64,
    /// Mean training loss over the epoch.
    pub train_loss: f64,
    /// Mean training trajectory MSE.
    pub train_trajectory: f64,
    /// Mean outlier-exposure hinge (0 when off).
    #[serde(default)]
    pub train_invalid: f64,
    /// Validation loss (dropout off).
    pub val_loss: f64,
    /// Validation trajectory MSE.
    pub val_trajectory: f64,
    /// Validation goal MSE.
    pub val_goal: f64,
    /// Learning rate at the end of the epoch.
    pub lr: f64,
    /// Training throughput.
    pub samples_per_s: f64,
    /// Wall time of the epoch, seconds.
    pub wall_s: f64,
}

/// Resume state, `state.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TrainerState {
    /// Completed epochs.
    pub epoch: usize,
    /// Optimizer steps.
    pub step: u64,
    /// Best validation loss so far.
    pub best_val_loss: f64,
    /// Epoch of the best validation loss.
    pub best_epoch: usize,
}

/// Where a run's files live.
pub struct RunDir {
    /// The directory.
    pub root: PathBuf,
}

impl RunDir {
    /// `config.json`.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.json")
    }
    /// `model.safetensors`.
    pub fn model(&self) -> PathBuf {
        self.root.join("model.safetensors")
    }
    /// `best/model.safetensors`.
    pub fn best_model(&self) -> PathBuf {
        self.root.join("best").join("model.safetensors")
    }
    /// `optimizer.safetensors`.
    pub fn optimizer(&self) -> PathBuf {
        self.root.join("optimizer.safetensors")
    }
    /// `state.json`.
    pub fn state(&self) -> PathBuf {
        self.root.join("state.json")
    }
    /// `metrics.jsonl`.
    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }
}

/// Reads and parses a JSON file, naming the file on failure.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| TrainError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| TrainError::format(path, "-", e.to_string()))
}

fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(v)
        .map_err(|e| TrainError::format(path, "-", e.to_string()))?;
    write_atomic(path, text.as_bytes())
}

/// Sorted name → variable map of a VarMap.
pub fn named_vars(vm: &VarMap) -> BTreeMap<String, Var> {
    vm.data()
        .lock()
        .map(|d| d.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
        .unwrap_or_default()
}

/// Saves the VarMap's weights atomically.
pub fn save_weights(vm: &VarMap, path: &Path) -> Result<()> {
    let tensors: HashMap<String, Tensor> = named_vars(vm)
        .into_iter()
        .map(|(k, v)| (k, v.as_tensor().clone()))
        .collect();
    save_tensors_atomic(path, &tensors)
}

/// Loads weights into an already-built VarMap: every variable must be present with its
/// shape, and the file must hold nothing else (a mismatched config shows up here).
pub fn load_weights(vm: &VarMap, path: &Path) -> Result<()> {
    let tensors = load_tensors(path, &Device::Cpu)?;
    let vars = named_vars(vm);
    for (name, var) in &vars {
        let t = tensors
            .get(name)
            .ok_or_else(|| TrainError::corrupt(path, format!("missing tensor `{name}`")))?;
        if t.dims() != var.dims() {
            return Err(TrainError::corrupt(
                path,
                format!(
                    "tensor `{name}` has shape {:?}, the config expects {:?}",
                    t.dims(),
                    var.dims()
                ),
            ));
        }
        let t = t.to_dtype(var.dtype())?.to_device(var.device())?;
        // Reject NaN/inf weights: a bit flip in an exponent must not load silently.
        let probe = t
            .sub(&t)?
            .sum_all()?
            .to_dtype(DType::F64)?
            .to_scalar::<f64>()?;
        if !probe.is_finite() {
            return Err(TrainError::corrupt(
                path,
                format!("tensor `{name}` holds non-finite values"),
            ));
        }
        var.set(&t)?;
    }
    if let Some(extra) = tensors.keys().find(|k| !vars.contains_key(*k)) {
        return Err(TrainError::corrupt(
            path,
            format!("unexpected tensor `{extra}`: the weights do not match the config"),
        ));
    }
    Ok(())
}

/// How a training run ended.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrainSummary {
    /// Epochs completed in total (across resumes).
    pub epochs: usize,
    /// Optimizer steps in total.
    pub steps: u64,
    /// Best validation loss and its epoch.
    pub best_val_loss: f64,
    /// Epoch of the best validation loss.
    pub best_epoch: usize,
    /// Why training stopped early, if it did.
    pub stopped_early: Option<String>,
    /// Mean training throughput of this invocation, samples/s.
    pub samples_per_s: f64,
}

/// Options of one invocation.
pub struct TrainOptions<'a> {
    /// The run directory.
    pub out: &'a Path,
    /// Continue from the checkpoint in `out`.
    pub resume: bool,
    /// Frozen word vectors (vocab, l_w).
    pub embeddings: Tensor,
    /// Show a progress bar.
    pub progress: bool,
    /// Called after every optimizer step with (step, loss): used by tests and the CLI.
    pub on_step: Option<&'a mut dyn FnMut(u64, f64)>,
    /// Stop after this many epochs in this invocation (time-sliced training; resume later
    /// with the same config and get exactly the uninterrupted run).
    pub max_epochs_now: Option<usize>,
}

/// Trains (or resumes) a run on the CPU.
pub fn train(
    cfg: &RunConfig,
    train_split: &SplitData,
    val_split: &SplitData,
    data: Option<DataRef>,
    opts: TrainOptions<'_>,
) -> Result<TrainSummary> {
    train_on(cfg, train_split, val_split, data, opts, &Device::Cpu)
}

/// Trains (or resumes) a run with the model, optimizer state and batches on `device`.
/// Checkpoints are device-independent: a run trained on one device resumes on another.
pub fn train_on(
    cfg: &RunConfig,
    train_split: &SplitData,
    val_split: &SplitData,
    data: Option<DataRef>,
    mut opts: TrainOptions<'_>,
    device: &Device,
) -> Result<TrainSummary> {
    if train_split.is_empty() || val_split.is_empty() {
        return Err(TrainError::InvalidArgument {
            what: "data",
            message: format!(
                "need training and validation episodes (got {} and {})",
                train_split.len(),
                val_split.len()
            ),
        });
    }
    let dev = device.clone();
    let dir = RunDir {
        root: opts.out.to_path_buf(),
    };
    std::fs::create_dir_all(dir.root.join("best")).map_err(|e| TrainError::io(&dir.root, e))?;
    let p = &cfg.train;

    // Config: fixed at the first invocation; a resume must match it.
    let mut cfg = cfg.clone();
    let (state, norm) = if opts.resume && dir.state().exists() {
        let saved: RunConfig = read_json(&dir.config())?;
        if saved.model != cfg.model {
            return Err(TrainError::Refused {
                path: dir.config(),
                message: "the model config differs from the run being resumed".into(),
            });
        }
        let state: TrainerState = read_json(&dir.state())?;
        let norm = saved.joint_norm.clone();
        (Some(state), norm)
    } else {
        if dir.config().exists() && !opts.resume {
            return Err(TrainError::Refused {
                path: dir.root.clone(),
                message:
                    "holds a run already: pass --resume to continue it, or choose another --out"
                        .into(),
            });
        }
        (None, JointNorm::fit(&train_split.joints))
    };
    // Use the normalization exactly as `config.json` stores it, so a resumed run (which
    // reads it back) computes with bit-identical values.
    let norm: JointNorm = serde_json::to_string(&norm)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(norm);
    cfg.joint_norm = norm.clone();
    cfg.data = data;
    write_json(&dir.config(), &cfg)?;

    // Model and optimizer, seeded.
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
    let model = Mpn::new(&cfg.model, opts.embeddings.to_device(&dev)?, vb)?;
    seed_init(&vm, p.seed)?;
    let vars = named_vars(&vm);
    let mut opt = AdamW::new(&vars, p.adamw.clone())?;
    let mut state = match state {
        Some(s) => {
            load_weights(&vm, &dir.model())?;
            let tensors: BTreeMap<String, Tensor> =
                load_tensors(&dir.optimizer(), &dev)?.into_iter().collect();
            opt.load_state(&tensors, s.step, &dir.optimizer())?;
            truncate_metrics(&dir.metrics(), s.epoch)?;
            s
        }
        None => {
            let _ = std::fs::remove_file(dir.metrics());
            TrainerState {
                epoch: 0,
                step: 0,
                best_val_loss: f64::INFINITY,
                best_epoch: 0,
            }
        }
    };

    let n = train_split.len();
    let steps_per_epoch = n.div_ceil(p.batch_size) as u64;
    let total_steps = steps_per_epoch * p.epochs as u64;
    let bar = if opts.progress {
        indicatif::ProgressBar::new(total_steps)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} steps {elapsed_precise} eta {eta} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position(state.step);
    let run_start = Instant::now();
    let mut trained = 0usize;
    let mut stopped_early = None;
    let first_epoch = state.epoch;
    while state.epoch < p.epochs {
        if opts
            .max_epochs_now
            .is_some_and(|m| state.epoch - first_epoch >= m)
        {
            break;
        }
        let epoch = state.epoch + 1;
        let t0 = Instant::now();
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(
            p.seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        ));
        let (mut sum, mut sum_traj, mut sum_inv, mut count) = (0.0, 0.0, 0.0, 0usize);
        for chunk in order.chunks(p.batch_size) {
            // Dropout masks come from the model's seeded RNG (and, for candle's own
            // dropout on devices that can be seeded, the device RNG): reseed both per step
            // from (seed, step) so a resumed run draws exactly what the uninterrupted run
            // would have. (Before this reseed the model RNG ran on from its construction,
            // so a resumed run restarted the mask stream and differed after the resume.)
            let step_seed = p
                .seed
                .wrapping_add(state.step.wrapping_mul(0x2545_F491_4F6C_DD1D));
            model.reseed(step_seed);
            dev.set_seed(step_seed).ok();
            let batch =
                make_batch_with_invalid(train_split, chunk, p.invalid_per_batch, &norm, &dev)?;
            let terms = loss(&model, &batch, p, true)?;
            let value = terms.total.to_scalar::<f32>()? as f64;
            if !value.is_finite() {
                return Err(TrainError::NotConverging(format!(
                    "loss became {value} at step {} (epoch {epoch}); the last good checkpoint is {} (epoch {})",
                    state.step + 1,
                    dir.model().display(),
                    state.epoch
                )));
            }
            let mut grads = terms.total.backward()?;
            if p.grad_clip > 0.0 {
                clip_grad_norm(&vars, &mut grads, p.grad_clip)?;
            }
            let lr = lr_at(
                state.step,
                total_steps,
                p.warmup_steps,
                p.lr,
                p.final_lr_fraction,
            );
            opt.step(&grads, lr)?;
            state.step += 1;
            sum += value * chunk.len() as f64;
            sum_traj += terms.trajectory * chunk.len() as f64;
            sum_inv += terms.invalid * chunk.len() as f64;
            count += chunk.len();
            trained += chunk.len();
            if let Some(cb) = opts.on_step.as_mut() {
                cb(state.step, value);
            }
            bar.set_position(state.step);
            bar.set_message(format!(
                "epoch {epoch} loss {:.4} {:.0} samples/s",
                sum / count as f64,
                trained as f64 / run_start.elapsed().as_secs_f64()
            ));
        }
        let train_wall = t0.elapsed().as_secs_f64();
        let (val_loss, val_traj, val_goal) = evaluate_loss(&model, val_split, &norm, p, &dev)?;
        state.epoch = epoch;
        let improved = val_loss < state.best_val_loss;
        if improved {
            state.best_val_loss = val_loss;
            state.best_epoch = epoch;
        }
        let m = EpochMetrics {
            epoch,
            step: state.step,
            train_loss: sum / count as f64,
            train_trajectory: sum_traj / count as f64,
            train_invalid: sum_inv / count as f64,
            val_loss,
            val_trajectory: val_traj,
            val_goal,
            lr: lr_at(
                state.step.saturating_sub(1),
                total_steps,
                p.warmup_steps,
                p.lr,
                p.final_lr_fraction,
            ),
            samples_per_s: count as f64 / train_wall,
            wall_s: t0.elapsed().as_secs_f64(),
        };
        // Checkpoint: weights and optimizer first, then the state that points at them.
        save_weights(&vm, &dir.model())?;
        if improved {
            save_weights(&vm, &dir.best_model())?;
            write_json(&dir.root.join("best").join("config.json"), &cfg)?;
        }
        let (moments, step) = opt.state();
        save_tensors_atomic(&dir.optimizer(), &moments.into_iter().collect())?;
        debug_assert_eq!(step, state.step);
        append_metrics(&dir.metrics(), &m)?;
        write_json(&dir.state(), &state)?;
        let inv = if p.invalid_per_batch > 0 {
            format!(" invalid hinge {:.5}", m.train_invalid)
        } else {
            String::new()
        };
        bar.println(format!(
            "epoch {epoch}: train {:.5} val {:.5} (traj {:.5}, goal {:.5}){inv} {:.0} samples/s",
            m.train_loss, m.val_loss, m.val_trajectory, m.val_goal, m.samples_per_s
        ));
        if !val_loss.is_finite() {
            return Err(TrainError::NotConverging(format!(
                "validation loss became {val_loss} at epoch {epoch}; the best checkpoint is {} (epoch {})",
                dir.best_model().display(),
                state.best_epoch
            )));
        }
        if p.patience > 0 && epoch - state.best_epoch >= p.patience {
            stopped_early = Some(format!(
                "validation loss has not improved for {} epochs (best {:.5} at epoch {})",
                p.patience, state.best_val_loss, state.best_epoch
            ));
            bar.println(stopped_early.clone().unwrap_or_default());
            break;
        }
    }
    bar.finish_and_clear();
    let _ = crate::plot::loss_curve(&dir.metrics(), &dir.root.join("loss.png"));
    Ok(TrainSummary {
        epochs: state.epoch,
        steps: state.step,
        best_val_loss: state.best_val_loss,
        best_epoch: state.best_epoch,
        stopped_early,
        samples_per_s: trained as f64 / run_start.elapsed().as_secs_f64().max(1e-9),
    })
}

/// Re-initializes every variable from a seeded RNG (candle's own initializers draw from a
/// global RNG): weights ~ U(−1/√fan_in, 1/√fan_in) like candle's defaults, biases 0.
fn seed_init(vm: &VarMap, seed: u64) -> Result<()> {
    use rand::Rng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for (name, var) in named_vars(vm) {
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let values: Vec<f32> = if name.ends_with("bias") || dims.len() < 2 {
            vec![0.0; n]
        } else {
            let fan_in: usize = dims[1..].iter().product();
            let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
            (0..n).map(|_| rng.random_range(-bound..bound)).collect()
        };
        var.set(&Tensor::from_vec(values, dims.as_slice(), var.device())?.to_dtype(var.dtype())?)?;
    }
    Ok(())
}

/// Mean validation loss terms with dropout off: (total, trajectory, goal).
pub fn evaluate_loss(
    model: &Mpn,
    data: &SplitData,
    norm: &JointNorm,
    p: &TrainParams,
    dev: &Device,
) -> Result<(f64, f64, f64)> {
    let idx: Vec<usize> = (0..data.len()).collect();
    let (mut tot, mut traj, mut goal) = (0.0, 0.0, 0.0);
    for chunk in idx.chunks(p.batch_size.max(1)) {
        let batch = make_batch(data, chunk, norm, dev)?;
        let t = loss(model, &batch, p, false)?;
        let w = chunk.len() as f64;
        tot += t.total.to_scalar::<f32>()? as f64 * w;
        traj += t.trajectory * w;
        goal += t.goal * w;
    }
    let n = data.len() as f64;
    Ok((tot / n, traj / n, goal / n))
}

fn append_metrics(path: &Path, m: &EpochMetrics) -> Result<()> {
    // Rewrite the whole (small) file atomically: an appended line can never be half there.
    let mut text = std::fs::read_to_string(path).unwrap_or_default();
    let line =
        serde_json::to_string(m).map_err(|e| TrainError::format(path, "-", e.to_string()))?;
    text.push_str(&line);
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

fn truncate_metrics(path: &Path, epochs: usize) -> Result<()> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| serde_json::from_str::<EpochMetrics>(l).is_ok_and(|m| m.epoch <= epochs))
        .collect();
    let mut out = kept.join("\n");
    if !out.is_empty() {
        out.push('\n');
    }
    write_atomic(path, out.as_bytes())
}

/// Reads `metrics.jsonl`.
pub fn read_metrics(path: &Path) -> Result<Vec<EpochMetrics>> {
    let text = std::fs::read_to_string(path).map_err(|e| TrainError::io(path, e))?;
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map_err(|e| TrainError::format(path, format!("line {}", i + 1), e.to_string()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vocab::Language;

    /// The unfused reference: full forward pass, then the trajectory MSE.
    fn unfused_loss(model: &Mpn, batch: &Batch, p: &TrainParams) -> Result<LossTerms> {
        let out = model.forward_t(&batch.input, true)?;
        let traj = mpn_dmp::trajectory_mse(&out.trajectory, &batch.target, Some(&p.dof_weights))?;
        goal_and_total(traj, &out.goal, batch, p)
    }

    #[test]
    fn fused_loss_matches_the_unfused_rollout() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/configs/tiny.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let mut cfg = RunConfig::from_toml(&text, &path, &[]).unwrap();
        // Unequal DOF weights, so a mix-up of the DOF axis cannot go unnoticed.
        cfg.train.dof_weights = [1.0, 0.5, 2.0, 1.5, 0.25, 1.0, 3.0];
        let dev = Device::Cpu;
        let language = Language::load(&cfg.language).unwrap();
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let model = Mpn::new(&cfg.model, language.embeddings().unwrap(), vb).unwrap();
        seed_init(&vm, 3).unwrap();
        let (b, v) = (5, &cfg.model.vision);
        let t = cfg.model.dmp.steps;
        // Deterministic pseudo-random values in [-1, 1).
        let noise = |n: usize, seed: u32| -> Vec<f32> {
            (0..n as u32)
                .map(|i| {
                    let h = (i ^ seed).wrapping_mul(0x9E37_79B9).rotate_left(13);
                    (h.wrapping_mul(0x85EB_CA6B) >> 8) as f32 / (1u32 << 23) as f32 - 1.0
                })
                .collect()
        };
        let target = Tensor::from_vec(noise(b * t * DOFS, 1), (b, t, DOFS), &dev).unwrap();
        let batch = Batch {
            input: MpnInput {
                images: Tensor::from_vec(
                    noise(b * 3 * v.image_height * v.image_width, 2),
                    (b, 3, v.image_height, v.image_width),
                    &dev,
                )
                .unwrap(),
                tokens: Tensor::ones((b, cfg.model.language.sentence_len), DType::U32, &dev)
                    .unwrap(),
                start: target.narrow(1, 0, 1).unwrap().squeeze(1).unwrap(),
            },
            target,
            invalid: None,
        };
        // Same dropout masks for both passes.
        model.reseed(11);
        let fused = loss(&model, &batch, &cfg.train, true).unwrap();
        model.reseed(11);
        let plain = unfused_loss(&model, &batch, &cfg.train).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * b.abs().max(1e-3);
        assert!(fused.trajectory > 0.0);
        assert!(
            close(fused.trajectory, plain.trajectory),
            "trajectory loss {} (fused) vs {} (unfused)",
            fused.trajectory,
            plain.trajectory
        );
        assert_eq!(fused.goal, plain.goal);
        let (gf, gp) = (
            fused.total.backward().unwrap(),
            plain.total.backward().unwrap(),
        );
        let vars = named_vars(&vm);
        assert!(!vars.is_empty());
        for (name, var) in vars {
            let (a, b) = match (gf.get(var.as_tensor()), gp.get(var.as_tensor())) {
                (Some(a), Some(b)) => (a, b),
                (None, None) => continue,
                (a, b) => panic!(
                    "{name}: gradient present fused {} unfused {}",
                    a.is_some(),
                    b.is_some()
                ),
            };
            let diff = (a - b)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            let scale = b
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(
                diff <= 1e-4 * scale.max(1e-6),
                "{name}: max gradient difference {diff} (scale {scale})"
            );
        }
    }
}
