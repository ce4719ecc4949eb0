//! Evaluation in physics: a [`Policy`] on fresh, seeded scenarios per condition, success
//! rates with Wilson intervals, target errors, and MC-dropout uncertainty as a detector of
//! invalid commands; reports (Markdown + PNG) and single-command runs with figures.
//!
//! # Conditions
//!
//! [`EvalCondition`]: `color`, `size`, `shape` (scenes where only that feature tells the
//! target apart, command naming only that feature), `heldout_words` (unconditioned scenes,
//! minimal naming, every command uses a held-out word or template) and `six_bowls` (six
//! bowls, one more than training scenes hold). Every condition runs `episodes` scenarios:
//! scene → [`mpn_sim::render`] → [`Policy::act`] (batched) → [`mpn_sim::execute`] (rayon).
//!
//! # Seeds
//!
//! Scenario `i` of condition `c` is [`scenario`]`(c, seed, i, …)`: its scene seed is
//! [`crate::dataset::eval_seed`]`(seed, c.tag(), i + attempt · 2^40)`, a domain that never
//! meets a training or validation scene of the dataset with the same `seed` (pass the
//! dataset's seed; the default 0 is `gen-data`'s default). Scenes the scripted
//! demonstrator cannot solve are resampled (next attempt), as in data generation. Same
//! seed → same scenes, sentences and (for a deterministic policy) the same report, except
//! the timings.
//!
//! # Metrics
//!
//! * success: the cube rests inside the target bowl ([`mpn_sim::Outcome::success`]);
//!   `success_rate` with a 95 % Wilson interval ([`crate::stats::wilson95`]);
//! * `target_error_cm`: plan-view distance from the resting cube to the target bowl's
//!   centre, over the episodes where the cube came to rest on the table (success, wrong
//!   bowl, missed every bowl). Episodes where it did not (trajectory rejected, never
//!   released, fell off the table, did not settle, physics diverged) have no error; they
//!   are counted in `failures` by reason. `null` when no episode landed;
//! * uncertainty: for `M` scenes, a valid command and a command naming a bowl kind absent
//!   from the scene; `K` stochastic passes ([`Policy::sample_goals`]); the *spread* of an
//!   observation is [`goal_spread`]: the standard deviation over the passes of each of the
//!   6 joint channels of the goal (radians, population std), averaged over the channels;
//!   `auroc_invalid` is the AUROC of the spread as a detector of invalid commands
//!   ([`crate::stats::auroc`], 0.5 = no better than chance).
//!
//! The JSON form of [`EvalReport`] and the report files are described in
//! `docs/evaluation.md`.

mod command;
mod figures;
mod report;
mod scenario;

use std::collections::BTreeMap;
use std::time::Instant;

use indicatif::ProgressBar;
use mpn_sim::{execute, render, CameraConfig, DemoConfig, Failure, Outcome, Robot};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::policy::{Observation, Policy};
use crate::stats::{auroc, summarize, wilson95, Summary};
use crate::{Result, TrainError};

pub use command::{
    normalize_sentence, parse_target, run_command, BowlInfo, CommandOutcome, NamedTarget,
    SceneInfo, MAX_SENTENCE_WORDS,
};
pub use figures::{
    annotated_scene, rollout_gif, scene_figure, trajectory_figure, SceneMarks, GIF_FRAMES,
};
pub use report::{write_report, ReportFiles};
pub use scenario::{
    scenario, scenario_seed, uncertainty_scenario, EvalCondition, Scenario, UncertaintyScenario,
    MAX_SCENARIO_ATTEMPTS, MAX_SCENARIO_INDEX, TAG_UNCERTAINTY,
};

/// Version of the evaluation protocol (conditions, seeding, metrics); recorded in reports.
pub const EVAL_VERSION: u32 = 1;

/// Default number of uncertainty scenes: `min(episodes, DEFAULT_UNCERTAINTY_SCENES)`.
pub const DEFAULT_UNCERTAINTY_SCENES: usize = 200;

/// What [`evaluate`] runs.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalOptions {
    /// Label of the evaluated policy written into the report (e.g. the checkpoint path).
    pub checkpoint: String,
    /// Scenarios per condition (≥ 1).
    pub episodes: usize,
    /// Evaluation seed (use the training dataset's seed; see the module docs).
    pub seed: u64,
    /// Stochastic forward passes per uncertainty observation (0 skips the uncertainty test).
    pub mc_samples: usize,
    /// Uncertainty scenes `M` (each gives one valid and one invalid observation);
    /// `None` = `min(episodes, 200)`.
    pub uncertainty_scenes: Option<usize>,
    /// The camera the policy's training data used (its size must be the policy's
    /// [`Policy::image_size`]).
    pub camera: CameraConfig,
    /// Conditions to run, in report order.
    pub conditions: Vec<EvalCondition>,
    /// Observations per policy call.
    pub batch_size: usize,
    /// The scripted demonstrator used to reject unsolvable scenes (the data's demo config).
    pub demo: DemoConfig,
    /// Keep the per-episode records in the report (needed by [`write_report`]'s histograms
    /// and scene panels).
    pub keep_episodes: bool,
}

impl Default for EvalOptions {
    /// 500 episodes of every condition, seed 0, 30 MC passes on 200 scenes, the default
    /// camera, batches of 64.
    fn default() -> Self {
        EvalOptions {
            checkpoint: String::new(),
            episodes: 500,
            seed: 0,
            mc_samples: 30,
            uncertainty_scenes: None,
            camera: CameraConfig::default(),
            conditions: EvalCondition::ALL.to_vec(),
            batch_size: 64,
            demo: DemoConfig::default(),
            keep_episodes: true,
        }
    }
}

impl EvalOptions {
    /// The number of uncertainty scenes `M`.
    pub fn uncertainty_scene_count(&self) -> usize {
        self.uncertainty_scenes
            .unwrap_or_else(|| self.episodes.min(DEFAULT_UNCERTAINTY_SCENES))
    }

    fn validate(&self) -> Result<()> {
        let bad = |what: &'static str, message: String| {
            Err(TrainError::InvalidArgument { what, message })
        };
        if self.episodes == 0 && !self.conditions.is_empty() {
            return bad("episodes", "must be at least 1".into());
        }
        if self.episodes as u64 > MAX_SCENARIO_INDEX {
            return bad("episodes", format!("at most {MAX_SCENARIO_INDEX}"));
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1".into());
        }
        if self.camera.width == 0 || self.camera.height == 0 {
            return bad("camera", "image size must be at least 1 × 1".into());
        }
        let mut seen = Vec::new();
        for c in &self.conditions {
            if seen.contains(c) {
                return bad("conditions", format!("`{c}` listed twice"));
            }
            seen.push(*c);
        }
        Ok(())
    }
}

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
    fn new(s: &Scenario, unknown_words: Vec<String>, o: &Outcome) -> Self {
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
    /// [`EVAL_VERSION`].
    pub eval_version: u32,
    /// The camera the policy saw.
    pub camera: CameraConfig,
    /// Time per phase.
    pub timing: Timing,
    /// Per-episode records (empty unless [`EvalOptions::keep_episodes`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub episodes: Vec<EpisodeRecord>,
}

/// Spread of a set of goals from stochastic passes: the population standard deviation
/// over the passes of each joint channel (0–5; the gripper is ignored), averaged over the
/// six channels. Radians. NaN for an empty set or non-finite goals.
pub fn goal_spread(passes: &[[f32; 7]]) -> f64 {
    if passes.is_empty() {
        return f64::NAN;
    }
    let k = passes.len() as f64;
    let mut total = 0.0;
    for j in 0..6 {
        let mean = passes.iter().map(|g| g[j] as f64).sum::<f64>() / k;
        let var = passes
            .iter()
            .map(|g| (g[j] as f64 - mean).powi(2))
            .sum::<f64>()
            / k;
        total += var.sqrt();
    }
    total / 6.0
}

fn check_image_size<P: Policy + ?Sized>(policy: &P, cam: &CameraConfig) -> Result<()> {
    let want = policy.image_size();
    let have = (cam.height as usize, cam.width as usize);
    if want != have {
        return Err(TrainError::InvalidArgument {
            what: "camera",
            message: format!(
                "the policy expects {}×{} images (H×W) but the camera renders {}×{}",
                want.0, want.1, have.0, have.1
            ),
        });
    }
    Ok(())
}

fn policy_error(message: String) -> TrainError {
    TrainError::InvalidArgument {
        what: "policy",
        message,
    }
}

#[derive(Default)]
struct Phases {
    scenes: f64,
    policy: f64,
    physics: f64,
}

fn run_condition<P: Policy + ?Sized>(
    policy: &P,
    opts: &EvalOptions,
    condition: EvalCondition,
    robot: &Robot,
    bar: &ProgressBar,
    ph: &mut Phases,
) -> Result<Vec<EpisodeRecord>> {
    let n = opts.episodes;
    let mut out = Vec::with_capacity(n);
    let mut start = 0;
    while start < n {
        let end = (start + opts.batch_size).min(n);
        let t = Instant::now();
        let batch: Vec<(Scenario, Vec<u8>)> = (start..end)
            .into_par_iter()
            .map(|i| {
                let s = scenario(condition, opts.seed, i as u64, &opts.demo, robot)?;
                let image = render(&s.scene, &opts.camera).into_raw();
                Ok((s, image))
            })
            .collect::<Result<Vec<_>>>()?;
        ph.scenes += t.elapsed().as_secs_f64();
        let obs: Vec<Observation<'_>> = batch
            .iter()
            .map(|(s, image)| Observation {
                image,
                sentence: &s.instruction.text,
                start_joints: s.scene.start_joints,
            })
            .collect();
        let t = Instant::now();
        let actions = policy.act(&obs)?;
        ph.policy += t.elapsed().as_secs_f64();
        if actions.len() != obs.len() {
            return Err(policy_error(format!(
                "act returned {} actions for {} observations",
                actions.len(),
                obs.len()
            )));
        }
        let t = Instant::now();
        let outcomes: Vec<Outcome> = batch
            .par_iter()
            .zip(actions.par_iter())
            .map(|((s, _), a)| execute(robot, &s.scene, &a.trajectory, a.dt))
            .collect();
        ph.physics += t.elapsed().as_secs_f64();
        for (((s, _), a), o) in batch.iter().zip(actions).zip(&outcomes) {
            out.push(EpisodeRecord::new(s, a.unknown_words, o));
        }
        bar.inc((end - start) as u64);
        start = end;
    }
    Ok(out)
}

/// Runs the `episodes` scenarios of one condition and returns their records (scenario
/// order).
pub fn evaluate_condition<P: Policy + ?Sized>(
    policy: &P,
    opts: &EvalOptions,
    condition: EvalCondition,
    bar: &ProgressBar,
) -> Result<Vec<EpisodeRecord>> {
    opts.validate()?;
    check_image_size(policy, &opts.camera)?;
    let robot = Robot::ur5()?;
    run_condition(policy, opts, condition, &robot, bar, &mut Phases::default())
}

/// The uncertainty test alone: `M` scenes × (valid, invalid) commands × `K` passes.
pub fn evaluate_uncertainty<P: Policy + ?Sized>(
    policy: &P,
    opts: &EvalOptions,
    bar: &ProgressBar,
) -> Result<UncertaintyReport> {
    opts.validate()?;
    check_image_size(policy, &opts.camera)?;
    let robot = Robot::ur5()?;
    run_uncertainty(policy, opts, &robot, bar)
}

fn run_uncertainty<P: Policy + ?Sized>(
    policy: &P,
    opts: &EvalOptions,
    robot: &Robot,
    bar: &ProgressBar,
) -> Result<UncertaintyReport> {
    let k = opts.mc_samples;
    let m = if k == 0 {
        0
    } else {
        opts.uncertainty_scene_count()
    };
    let mut valid = Vec::with_capacity(m);
    let mut invalid = Vec::with_capacity(m);
    let mut non_finite = 0;
    // Each scene gives two observations.
    let per_call = (opts.batch_size / 2).max(1);
    let mut start = 0;
    while start < m {
        let end = (start + per_call).min(m);
        let batch: Vec<(UncertaintyScenario, Vec<u8>)> = (start..end)
            .into_par_iter()
            .map(|i| {
                let s = uncertainty_scenario(opts.seed, i as u64, &opts.demo, robot)?;
                let image = render(&s.scene, &opts.camera).into_raw();
                Ok((s, image))
            })
            .collect::<Result<Vec<_>>>()?;
        let mut obs = Vec::with_capacity(2 * batch.len());
        for (s, image) in &batch {
            for sentence in [&s.valid.text, &s.invalid.text] {
                obs.push(Observation {
                    image,
                    sentence,
                    start_joints: s.scene.start_joints,
                });
            }
        }
        let goals = policy.sample_goals(&obs, k)?;
        if goals.len() != obs.len() || goals.iter().any(|g| g.len() != k) {
            return Err(policy_error(format!(
                "sample_goals returned {} goal sets for {} observations (expected {k} passes each)",
                goals.len(),
                obs.len()
            )));
        }
        for (i, g) in goals.iter().enumerate() {
            let spread = goal_spread(g);
            if !spread.is_finite() {
                non_finite += 1;
            } else if i % 2 == 0 {
                valid.push(spread);
            } else {
                invalid.push(spread);
            }
        }
        bar.inc(obs.len() as u64);
        start = end;
    }
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    Ok(UncertaintyReport {
        mc_samples: k,
        scenes: m,
        valid_goal_std_mean: mean(&valid),
        invalid_goal_std_mean: mean(&invalid),
        auroc_invalid: auroc(&invalid, &valid),
        non_finite,
        valid_goal_std: valid,
        invalid_goal_std: invalid,
    })
}

/// Evaluates `policy`: every condition of `opts.conditions` (`opts.episodes` scenarios
/// each), then the uncertainty test. `bar`'s length is set to the number of observations
/// and advanced as batches finish. Deterministic in `opts` for a deterministic policy
/// (timings aside).
pub fn evaluate<P: Policy + ?Sized>(
    policy: &P,
    opts: &EvalOptions,
    bar: &ProgressBar,
) -> Result<EvalReport> {
    let t0 = Instant::now();
    opts.validate()?;
    check_image_size(policy, &opts.camera)?;
    let robot = Robot::ur5()?;
    let m = if opts.mc_samples == 0 {
        0
    } else {
        opts.uncertainty_scene_count()
    };
    bar.set_length((opts.conditions.len() * opts.episodes + 2 * m) as u64);
    let mut ph = Phases::default();
    let mut conditions = Vec::new();
    let mut episodes = Vec::new();
    for &c in &opts.conditions {
        bar.set_message(c.name());
        let records = run_condition(policy, opts, c, &robot, bar, &mut ph)?;
        conditions.push((c, summarize_condition(&records)));
        if opts.keep_episodes {
            episodes.extend(records);
        }
    }
    let condition_s = t0.elapsed().as_secs_f64();
    bar.set_message("uncertainty");
    let t = Instant::now();
    let uncertainty = run_uncertainty(policy, opts, &robot, bar)?;
    let uncertainty_s = t.elapsed().as_secs_f64();
    let n = opts.conditions.len() * opts.episodes;
    Ok(EvalReport {
        checkpoint: opts.checkpoint.clone(),
        seed: opts.seed,
        conditions: ConditionMap(conditions),
        uncertainty,
        wall_s: t0.elapsed().as_secs_f64(),
        eval_version: EVAL_VERSION,
        camera: opts.camera.clone(),
        timing: Timing {
            scenes_s: ph.scenes,
            policy_s: ph.policy,
            physics_s: ph.physics,
            uncertainty_s,
            episodes_per_s: if condition_s > 0.0 {
                n as f64 / condition_s
            } else {
                0.0
            },
        },
        episodes,
    })
}
