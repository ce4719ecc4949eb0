//! The goal-spread threshold of a checkpoint: above it, the policy is unsure what a command
//! means (it names no bowl on the table, or is ambiguous), so `xtask run` can say so and
//! decline to move.
//!
//! The threshold is the [`QUANTILE`] quantile of the goal spread over valid commands on
//! calibration scenes: scenes of their own seed domain
//! ([`mpn_data::seeds::TAG_CALIBRATION`]), disjoint from training, validation and
//! evaluation scenes. About 5 % of valid commands are therefore flagged; how many invalid
//! ones exceed it is recorded too. It is stored beside the weights as `calibration.json`.

use std::path::Path;

use mpn_data::NoProgress;
use mpn_eval::{evaluate_uncertainty, EvalOptions, Policy};
use mpn_sim::CameraConfig;
use serde::{Deserialize, Serialize};

use crate::run::{read_json, write_json};
use crate::{Result, TrainError};

/// Quantile of the valid commands' spreads used as the threshold.
pub const QUANTILE: f64 = 0.95;
/// File name of the calibration inside a checkpoint directory.
pub const CALIBRATION_FILE: &str = "calibration.json";

/// A checkpoint's calibrated spread threshold and how it was measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Goal spread (radians) above which a command is uncertain.
    pub goal_std_threshold: f64,
    /// The quantile of valid spreads it is ([`QUANTILE`]).
    pub quantile: f64,
    /// Calibration scenes (one valid and one invalid command each).
    pub scenes: usize,
    /// MC-dropout passes per command.
    pub mc_samples: usize,
    /// Seed of the calibration scenes (domain [`mpn_data::seeds::TAG_CALIBRATION`]).
    pub seed: u64,
    /// Fraction of the calibration's invalid commands above the threshold (the detection
    /// rate at this threshold).
    pub invalid_above: f64,
    /// AUROC of the spread on the calibration scenes.
    pub auroc_invalid: Option<f64>,
}

/// The `q` quantile (nearest rank) of `v`; NaN for an empty slice.
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let rank = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len());
    s[rank - 1]
}

/// Measures the threshold of `policy` (which sees images from `camera`) on `scenes`
/// calibration scenes with `mc_samples` passes.
pub fn calibrate<P: Policy + ?Sized>(
    policy: &P,
    camera: &CameraConfig,
    scenes: usize,
    mc_samples: usize,
    seed: u64,
) -> Result<Calibration> {
    let opts = EvalOptions {
        checkpoint: String::new(),
        episodes: scenes,
        seed,
        mc_samples,
        uncertainty_scenes: Some(scenes),
        camera: camera.clone(),
        conditions: Vec::new(),
        uncertainty_tag: mpn_data::seeds::TAG_CALIBRATION,
        keep_episodes: false,
        ..EvalOptions::default()
    };
    let r = evaluate_uncertainty(policy, &opts, &NoProgress)?;
    let t = quantile(&r.valid_goal_std, QUANTILE);
    if !t.is_finite() {
        return Err(TrainError::InvalidArgument {
            what: "calibration",
            message: "no finite goal spread on the calibration scenes".into(),
        });
    }
    let above = r.invalid_goal_std.iter().filter(|&&s| s > t).count();
    Ok(Calibration {
        goal_std_threshold: t,
        quantile: QUANTILE,
        scenes,
        mc_samples,
        seed,
        invalid_above: above as f64 / r.invalid_goal_std.len().max(1) as f64,
        auroc_invalid: r.auroc_invalid,
    })
}

/// Writes `calibration.json` into the checkpoint directory `dir`.
pub fn save(dir: &Path, c: &Calibration) -> Result<()> {
    write_json(&dir.join(CALIBRATION_FILE), c)
}

/// Reads `dir/calibration.json` if there is one.
pub fn load(dir: &Path) -> Result<Option<Calibration>> {
    let p = dir.join(CALIBRATION_FILE);
    if !p.exists() {
        return Ok(None);
    }
    read_json(&p).map(Some)
}

#[cfg(test)]
mod tests {
    use super::quantile;

    #[test]
    fn nearest_rank_quantile() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.95), 95.0);
        assert_eq!(quantile(&[3.0], 0.95), 3.0);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
