//! A run's configuration: training hyperparameters ([`TrainParams`]) and everything a
//! run directory's `config.json` records ([`RunConfig`]), parsed from a TOML preset with
//! `key=value` overrides and range-checked field by field.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::data::DataRef;
use crate::model::{JointNorm, MpnConfig, DOFS};
use crate::optim::AdamWConfig;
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
    /// absent from their scene ([`crate::data::SplitData::invalid_tokens`]), twice, with independent
    /// dropout masks, and [`crate::loss::invalid_spread_hinge`] pushes the two predicted goals apart.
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
    /// Weight of the landing term: the mean squared distance (cm²) between the tool
    /// positions (forward kinematics) of the predicted and demonstrated goals
    /// ([`crate::landing`]); 0 = off, the paper's joint-space losses only.
    #[serde(default)]
    pub landing_loss_weight: f64,
    /// Weight of the release term: the mean squared distance (cm²) between the tool
    /// positions of the predicted and demonstrated trajectories over the samples where the
    /// demonstration's gripper is open — where the cube is let go, which the goal alone does
    /// not fix (a trajectory that opens before it arrives drops the cube short); 0 = off.
    #[serde(default)]
    pub release_loss_weight: f64,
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
        for (w, field) in [
            (t.landing_loss_weight, "train.landing_loss_weight"),
            (t.release_loss_weight, "train.release_loss_weight"),
        ] {
            if !(w.is_finite() && w >= 0.0) {
                return bad(field, "must be finite and >= 0".into());
            }
        }
        if !(t.invalid_weight.is_finite() && t.invalid_weight >= 0.0) {
            return bad("train.invalid_weight", "must be finite and >= 0".into());
        }
        if self.model.language.sentence_len != self.language.tokenizer.sentence_len {
            return bad(
                "language.tokenizer.sentence_len",
                format!(
                    "{} must equal model.language.sentence_len ({})",
                    self.language.tokenizer.sentence_len, self.model.language.sentence_len
                ),
            );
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
