//! What an evaluation records: one line per episode, the per-condition aggregates, the
//! uncertainty test and the whole report (its JSON form is `docs/evaluation.md`).

use std::collections::BTreeMap;

use mpn_sim::{CameraConfig, Failure, Outcome};
use serde::{Deserialize, Serialize};

use crate::scenario::{EvalCondition, Scenario};
use crate::stats::{summarize, wilson95, Summary};

/// One evaluated episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Its condition.
    pub condition: EvalCondition,
    /// Index within the condition.
    pub index: u64,
    /// The scene seed (`mpn_sim::sample_scene(scene_seed, &condition.scene_spec())`
    /// rebuilds the scene).
    pub scene_seed: u64,
    /// The command.
    pub sentence: String,
    /// Index of the target bowl.
    pub target: usize,
    /// Number of bowls in the scene.
    pub bowls: usize,
    /// Bowl the cube rests in, if any.
    pub landed_in: Option<usize>,
    /// Where the cube ended, metres, base frame (`None` if not finite).
    pub landing: Option<[f64; 3]>,
    /// The cube rests in the target.
    pub success: bool,
    /// Plan-view distance of the resting cube to the target centre, cm; `None` when the
    /// cube did not come to rest on the table.
    pub target_error_cm: Option<f64>,
    /// Failure reason (`mpn_sim::Failure`'s snake_case tag), `None` on success.
    pub failure: Option<String>,
    /// Words of the command the policy does not know.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub unknown_words: Vec<String>,
}

/// The snake_case name of a failure (its serde tag).
pub fn failure_name(f: &Failure) -> &'static str {
    match f {
        Failure::WrongLength { .. } => "wrong_length",
        Failure::WrongChannels { .. } => "wrong_channels",
        Failure::InvalidDt { .. } => "invalid_dt",
        Failure::NonFinite { .. } => "non_finite",
        Failure::JointLimitExceeded { .. } => "joint_limit_exceeded",
        Failure::NeverReleased => "never_released",
        Failure::FellOffTable => "fell_off_table",
        Failure::DidNotSettle => "did_not_settle",
        Failure::PhysicsDiverged => "physics_diverged",
        Failure::MissedBowls => "missed_bowls",
        Failure::WrongBowl { .. } => "wrong_bowl",
    }
}

/// Whether the cube came to rest on the table (the target error is meaningful).
pub fn landed(o: &Outcome) -> bool {
    matches!(
        o.failure,
        None | Some(Failure::MissedBowls) | Some(Failure::WrongBowl { .. })
    ) && o.target_error_cm.is_finite()
}

impl EpisodeRecord {
    pub(crate) fn new(s: &Scenario, unknown_words: Vec<String>, o: &Outcome) -> Self {
        EpisodeRecord {
            condition: s.condition,
            index: s.index,
            scene_seed: s.scene.seed,
            sentence: s.instruction.text.clone(),
            target: s.scene.target,
            bowls: s.scene.bowls.len(),
            landed_in: o.landed_in,
            landing: o.landing.iter().all(|v| v.is_finite()).then_some(o.landing),
            success: o.success,
            target_error_cm: landed(o).then_some(o.target_error_cm),
            failure: o.failure.as_ref().map(|f| failure_name(f).to_string()),
            unknown_words,
        }
    }
}

/// Results of one condition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConditionReport {
    /// Episodes run.
    pub episodes: usize,
    /// Episodes whose cube rests in the target.
    pub successes: usize,
    /// `successes / episodes`.
    pub success_rate: f64,
    /// 95 % Wilson score interval of the success rate.
    pub wilson95: [f64; 2],
    /// Target error over the episodes whose cube came to rest on the table, cm.
    pub target_error_cm: Option<Summary>,
    /// Episodes whose cube came to rest on the table (the target error's sample size).
    pub landed: usize,
    /// Target error over the successful episodes, cm.
    pub target_error_cm_success: Option<Summary>,
    /// Failed episodes by reason (`wrong_bowl`, `missed_bowls`, `never_released`, …).
    pub failures: BTreeMap<String, usize>,
    /// Episodes whose command had words unknown to the policy.
    pub unknown_word_episodes: usize,
}

/// Aggregates episode records of one condition.
pub fn summarize_condition(records: &[EpisodeRecord]) -> ConditionReport {
    let n = records.len();
    let successes = records.iter().filter(|r| r.success).count();
    let errors: Vec<f64> = records.iter().filter_map(|r| r.target_error_cm).collect();
    let success_errors: Vec<f64> = records
        .iter()
        .filter(|r| r.success)
        .filter_map(|r| r.target_error_cm)
        .collect();
    let mut failures = BTreeMap::new();
    for f in records.iter().filter_map(|r| r.failure.as_ref()) {
        *failures.entry(f.clone()).or_insert(0) += 1;
    }
    let success_rate = if n == 0 {
        0.0
    } else {
        successes as f64 / n as f64
    };
    // `wilson95` can land a rounding error inside the rate at 0 % and 100 %
    // (e.g. `wilson95(10, 10)[1] = 1 − 1.1e−16`); the interval must contain the rate.
    let [lo, hi] = wilson95(successes, n);
    ConditionReport {
        episodes: n,
        successes,
        success_rate,
        wilson95: [lo.min(success_rate), hi.max(success_rate)],
        target_error_cm: summarize(&errors),
        landed: errors.len(),
        target_error_cm_success: summarize(&success_errors),
        failures,
        unknown_word_episodes: records
            .iter()
            .filter(|r| !r.unknown_words.is_empty())
            .count(),
    }
}

/// Condition reports in run order; serialized as a JSON object keyed by condition name.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ConditionMap(pub Vec<(EvalCondition, ConditionReport)>);

impl ConditionMap {
    /// The report of `c`, if it was run.
    pub fn get(&self, c: EvalCondition) -> Option<&ConditionReport> {
        self.0.iter().find(|(k, _)| *k == c).map(|(_, r)| r)
    }
}

impl Serialize for ConditionMap {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k.name(), v)?;
        }
        m.end()
    }
}

impl<'de> Deserialize<'de> for ConditionMap {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = ConditionMap;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a map from condition name to condition report")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut a: A,
            ) -> std::result::Result<ConditionMap, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = a.next_entry::<String, ConditionReport>()? {
                    let c = EvalCondition::from_name(&k).ok_or_else(|| {
                        serde::de::Error::custom(format!("unknown condition `{k}`"))
                    })?;
                    out.push((c, v));
                }
                Ok(ConditionMap(out))
            }
        }
        d.deserialize_map(V)
    }
}

/// The uncertainty test's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UncertaintyReport {
    /// Stochastic passes per observation `K`.
    pub mc_samples: usize,
    /// Scenes `M` (one valid and one invalid observation each).
    pub scenes: usize,
    /// Mean spread of the valid commands, radians (`null` when not run).
    pub valid_goal_std_mean: Option<f64>,
    /// Mean spread of the invalid commands, radians.
    pub invalid_goal_std_mean: Option<f64>,
    /// AUROC of the spread as a detector of invalid commands.
    pub auroc_invalid: Option<f64>,
    /// Observations whose goals were not all finite (left out of the means and the AUROC).
    pub non_finite: usize,
    /// Per-scene spreads of the valid commands (finite ones, scene order).
    pub valid_goal_std: Vec<f64>,
    /// Per-scene spreads of the invalid commands.
    pub invalid_goal_std: Vec<f64>,
    /// Sharded runs only: every scene's spreads by scene index (`null` where not finite),
    /// what [`crate::merge_reports`] needs to rebuild the unsharded figures.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub per_scene: Vec<SceneSpread>,
}

impl UncertaintyReport {
    /// The figures of `valid` and `invalid` spreads (finite ones, scene order): their means
    /// and the AUROC of the spread as a detector of invalid commands.
    pub fn from_spreads(
        mc_samples: usize,
        scenes: usize,
        valid: Vec<f64>,
        invalid: Vec<f64>,
        non_finite: usize,
        per_scene: Vec<SceneSpread>,
    ) -> UncertaintyReport {
        let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        UncertaintyReport {
            mc_samples,
            scenes,
            valid_goal_std_mean: mean(&valid),
            invalid_goal_std_mean: mean(&invalid),
            auroc_invalid: crate::stats::auroc(&invalid, &valid),
            non_finite,
            valid_goal_std: valid,
            invalid_goal_std: invalid,
            per_scene,
        }
    }
}

/// One uncertainty scene's spreads (sharded runs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneSpread {
    /// Scene index.
    pub index: u64,
    /// Spread of the valid command, `null` when not finite.
    pub valid: Option<f64>,
    /// Spread of the invalid command, `null` when not finite.
    pub invalid: Option<f64>,
}

/// Wall-clock breakdown, seconds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Scenario sampling (with the demonstrability check) and rendering.
    pub scenes_s: f64,
    /// Policy calls for the conditions.
    pub policy_s: f64,
    /// Physics.
    pub physics_s: f64,
    /// The whole uncertainty test (scenes, rendering, stochastic passes).
    pub uncertainty_s: f64,
    /// Condition episodes per second of condition time.
    pub episodes_per_s: f64,
}

/// Everything [`evaluate`] measured. See `docs/evaluation.md` for the JSON form.
///
/// [`evaluate`]: crate::evaluate
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// The evaluated policy's label.
    pub checkpoint: String,
    /// Evaluation seed.
    pub seed: u64,
    /// Results per condition.
    pub conditions: ConditionMap,
    /// The uncertainty test.
    pub uncertainty: UncertaintyReport,
    /// Wall-clock time of the whole evaluation, seconds.
    pub wall_s: f64,
    /// [`crate::EVAL_VERSION`].
    pub eval_version: u32,
    /// The camera the policy saw.
    pub camera: CameraConfig,
    /// Time per phase.
    pub timing: Timing,
    /// `[I, N]` for part I of a sharded evaluation ([`crate::EvalOptions::shard`]);
    /// absent for a whole one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<[usize; 2]>,
    /// Per-episode records (empty unless [`EvalOptions::keep_episodes`]).
    ///
    /// [`EvalOptions::keep_episodes`]: crate::EvalOptions::keep_episodes
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub episodes: Vec<EpisodeRecord>,
}
