//! A run directory and its files: where each lives ([`RunDir`]), the resume state, and
//! crash-safe JSON and weight I/O (temporary sibling, sync, rename).
//!
//! A run directory holds (burn-style: parameters and hyperparameters in separate files):
//! - `config.json` — [`crate::RunConfig`]: model, training hyperparameters, joint
//!   normalization, tokenizer settings and the dataset it was trained on; enough to
//!   rebuild the model;
//! - `model.safetensors` — the latest weights; `best/model.safetensors` — the best by
//!   validation loss;
//! - `optimizer.safetensors` + `state.json` — optimizer moments, step, epoch, best loss,
//!   for `--resume`;
//! - `metrics.jsonl` — one JSON line per epoch; `loss.png` — the loss curves.
//!
//! Every file is written to a temporary sibling and renamed, so a killed run leaves each
//! file either absent, the previous complete version, or the new complete version.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

use crate::{Result, TrainError};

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
    /// Set when the run was interrupted part-way through epoch `epoch + 1` (graceful
    /// preemption): how far that epoch got, so `--resume` continues it exactly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub in_epoch: Option<EpochProgress>,
}

/// How far an interrupted epoch got: its first `batches` batches are trained, and the
/// sample-weighted loss sums so far (so its metrics line equals the uninterrupted run's).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EpochProgress {
    /// Batches of the epoch already trained.
    pub batches: usize,
    /// Sum of batch loss × batch size.
    pub loss: f64,
    /// Sum of batch trajectory MSE × batch size.
    pub trajectory: f64,
    /// Sum of batch outlier-exposure hinge × batch size.
    pub invalid: f64,
    /// Sum of batch landing term (cm²) × batch size.
    #[serde(default)]
    pub landing: f64,
    /// Sum of batch release term (cm²) × batch size.
    #[serde(default)]
    pub release: f64,
    /// Samples trained in the epoch so far.
    pub count: usize,
    /// Training wall time of the epoch so far, seconds (informational).
    pub wall_s: f64,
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

pub(crate) fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(v)
        .map_err(|e| TrainError::format(path, "-", e.to_string()))?;
    Ok(mpn_data::atomic::write_atomic(path, text.as_bytes())?)
}

pub use mpn_nn::vars::{named_vars, seed_init};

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

/// Saves named tensors as safetensors at `path`, atomically, with the same permissions as
/// every other file of a run (serialized in memory, then [`mpn_data::atomic::write_atomic`]).
pub fn save_tensors_atomic(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    let mut named: Vec<(&str, &Tensor)> = tensors.iter().map(|(k, v)| (k.as_str(), v)).collect();
    named.sort_by_key(|(k, _)| *k);
    let bytes = safetensors::serialize(named, None)
        .map_err(|e| TrainError::corrupt(path, format!("cannot serialize tensors: {e}")))?;
    Ok(mpn_data::atomic::write_atomic(path, &bytes)?)
}

/// Loads a safetensors file, turning any parse failure into [`TrainError::Corrupt`] naming
/// the file (truncated, bit-flipped and non-safetensors files included).
pub fn load_tensors(path: &Path, device: &candle_core::Device) -> Result<HashMap<String, Tensor>> {
    let bytes = std::fs::read(path).map_err(|e| TrainError::io(path, e))?;
    candle_core::safetensors::load_buffer(&bytes, device)
        .map_err(|e| TrainError::corrupt(path, format!("not a valid safetensors file: {e}")))
}
