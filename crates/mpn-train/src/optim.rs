//! AdamW with named, saveable state, global-norm gradient clipping and a warm-up + cosine
//! learning-rate schedule.
//!
//! candle-nn's `AdamW` keeps its moments private, so a run could not resume exactly. This
//! one implements the same update (Loshchilov & Hutter 2019, as in candle-nn and PyTorch —
//! the integration tests pin it against candle-nn step for step) and stores its state under
//! the parameters' own names.

use std::collections::BTreeMap;

use candle_core::backprop::GradStore;
use candle_core::{DType, Tensor, Var};
use serde::{Deserialize, Serialize};

use crate::{adamw_update, Result, TrainError};

/// AdamW hyperparameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdamWConfig {
    /// First-moment decay β₁.
    pub beta1: f64,
    /// Second-moment decay β₂.
    pub beta2: f64,
    /// Denominator fuzz ε.
    pub eps: f64,
    /// Decoupled weight decay λ (applied as θ ← θ(1 − lr·λ)).
    pub weight_decay: f64,
}

impl Default for AdamWConfig {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.01,
        }
    }
}

/// Named parameters with their Adam moments.
pub struct AdamW {
    cfg: AdamWConfig,
    params: Vec<(String, Var, Var, Var)>,
    step: u64,
}

impl AdamW {
    /// An optimizer over `vars` (name → variable), e.g. a `VarMap`'s data. Non-float
    /// variables are skipped; names are kept sorted so state files are deterministic.
    pub fn new(vars: &BTreeMap<String, Var>, cfg: AdamWConfig) -> Result<Self> {
        let params = vars
            .iter()
            .filter(|(_, v)| v.dtype().is_float())
            .map(|(name, v)| {
                let m = Var::zeros(v.shape(), v.dtype(), v.device())?;
                let s = Var::zeros(v.shape(), v.dtype(), v.device())?;
                Ok((name.clone(), v.clone(), m, s))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            cfg,
            params,
            step: 0,
        })
    }

    /// Optimizer steps taken so far.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// One update at learning rate `lr`. Parameters without a gradient are left alone.
    pub fn step(&mut self, grads: &GradStore, lr: f64) -> Result<()> {
        self.step += 1;
        let (b1, b2) = (self.cfg.beta1, self.cfg.beta2);
        let scale_m = 1.0 / (1.0 - b1.powi(self.step as i32));
        let scale_v = 1.0 / (1.0 - b2.powi(self.step as i32));
        let constants = adamw_update::Step {
            beta1: b1,
            beta2: b2,
            scale_m,
            scale_v,
            eps: self.cfg.eps,
            weight_decay: self.cfg.weight_decay,
            lr,
        };
        for (_, theta, m, v) in &self.params {
            if let Some(g) = grads.get(theta.as_tensor()) {
                adamw_update::update(theta, m, v, g, &constants)?;
            }
        }
        Ok(())
    }

    /// One training step's update as the trainer takes it: the global gradient-norm clip of
    /// [`clip_grad_norm`] over `vars` when `max_norm` > 0, then [`AdamW::step`] at `lr`.
    pub fn clip_and_step(
        &mut self,
        vars: &BTreeMap<String, Var>,
        grads: &mut GradStore,
        max_norm: f64,
        lr: f64,
    ) -> Result<()> {
        if max_norm > 0.0 {
            clip_grad_norm(vars, grads, max_norm)?;
        }
        self.step(grads, lr)
    }

    /// The state as named tensors (`m.<name>`, `v.<name>`) plus the step count, for a
    /// safetensors file.
    pub fn state(&self) -> (BTreeMap<String, Tensor>, u64) {
        let mut out = BTreeMap::new();
        for (name, _, m, v) in &self.params {
            out.insert(format!("m.{name}"), m.as_tensor().clone());
            out.insert(format!("v.{name}"), v.as_tensor().clone());
        }
        (out, self.step)
    }

    /// Restores a state written by [`AdamW::state`]; every moment must be present with the
    /// parameter's shape. `source` names the file in errors.
    pub fn load_state(
        &mut self,
        tensors: &BTreeMap<String, Tensor>,
        step: u64,
        source: &std::path::Path,
    ) -> Result<()> {
        for (name, theta, m, v) in &self.params {
            for (prefix, var) in [("m", m), ("v", v)] {
                let key = format!("{prefix}.{name}");
                let t = tensors.get(&key).ok_or_else(|| {
                    TrainError::corrupt(source, format!("missing tensor `{key}`"))
                })?;
                if t.dims() != theta.dims() {
                    return Err(TrainError::corrupt(
                        source,
                        format!(
                            "tensor `{key}` has shape {:?}, expected {:?}",
                            t.dims(),
                            theta.dims()
                        ),
                    ));
                }
                var.set(&t.to_dtype(theta.dtype())?.to_device(theta.device())?)?;
            }
        }
        self.step = step;
        Ok(())
    }
}

/// Scales all gradients so their global L2 norm is at most `max_norm`; returns the norm
/// before clipping (NaN/inf propagate, so the caller can detect divergence).
pub fn clip_grad_norm(
    vars: &BTreeMap<String, Var>,
    grads: &mut GradStore,
    max_norm: f64,
) -> Result<f64> {
    let mut total = 0.0f64;
    for v in vars.values() {
        if let Some(g) = grads.get(v.as_tensor()) {
            total += g
                .sqr()?
                .sum_all()?
                .to_dtype(DType::F64)?
                .to_scalar::<f64>()?;
        }
    }
    let norm = total.sqrt();
    if norm.is_finite() && norm > max_norm && max_norm > 0.0 {
        let scale = max_norm / norm;
        for v in vars.values() {
            if let Some(g) = grads.remove(v.as_tensor()) {
                grads.insert(v.as_tensor(), (g * scale)?);
            }
        }
    }
    Ok(norm)
}

/// Learning rate at `step` of `total`: linear warm-up over `warmup` steps to `peak`, then
/// cosine decay to `peak · final_fraction`.
pub fn lr_at(step: u64, total: u64, warmup: u64, peak: f64, final_fraction: f64) -> f64 {
    if step < warmup {
        return peak * (step + 1) as f64 / warmup as f64;
    }
    let span = total.saturating_sub(warmup).max(1) as f64;
    let progress = ((step - warmup) as f64 / span).min(1.0);
    let floor = peak * final_fraction;
    floor + (peak - floor) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_warms_up_then_decays_to_the_floor() {
        assert!((lr_at(0, 100, 10, 1.0, 0.1) - 0.1).abs() < 1e-12);
        assert!((lr_at(9, 100, 10, 1.0, 0.1) - 1.0).abs() < 1e-12);
        assert!((lr_at(10, 100, 10, 1.0, 0.1) - 1.0).abs() < 1e-12);
        assert!((lr_at(100, 100, 10, 1.0, 0.1) - 0.1).abs() < 1e-12);
        assert!(lr_at(50, 100, 10, 1.0, 0.1) < lr_at(30, 100, 10, 1.0, 0.1));
    }
}
