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
//! [`mpn_data::seeds::eval_seed`]`(seed, c.tag(), i + attempt · 2^40)`, a domain that never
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

use std::time::Instant;

use mpn_data::seeds::MAX_SCENARIO_INDEX;
use mpn_data::Progress;
use mpn_sim::{execute, render, CameraConfig, DemoConfig, Outcome, Robot};
use rayon::prelude::*;

use crate::policy::{Observation, Policy};
use crate::records::{
    summarize_condition, ConditionMap, EpisodeRecord, EvalReport, SceneSpread, Timing,
    UncertaintyReport,
};
use crate::scenario::{
    scenario, uncertainty_scenario_in, EvalCondition, Scenario, UncertaintyScenario,
};
use crate::stats::goal_spread;
use crate::{EvalError, Result};

/// Version of the evaluation protocol (conditions, seeding, metrics); recorded in reports.
pub const EVAL_VERSION: u32 = 2;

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
    /// Part `(I, N)` of a sharded evaluation: of every condition's batches of
    /// `batch_size` scenarios (and of the uncertainty test's batches), only those whose
    /// batch number is `I` mod `N` run. Each part's report keeps its records
    /// ([`EvalReport::shard`], per-scene spreads), and [`crate::merge_reports`] of all `N`
    /// parts equals the unsharded report (same `batch_size` and thread count; timings
    /// aside): every batch is evaluated exactly as in the unsharded run.
    pub shard: Option<(usize, usize)>,
    /// Seed domain of the uncertainty scenes ([`mpn_data::seeds::TAG_UNCERTAINTY`] for
    /// evaluation, [`mpn_data::seeds::TAG_CALIBRATION`] for calibrating a threshold).
    pub uncertainty_tag: u8,
    /// Keep the per-episode records in the report (needed by [`write_report`]'s histograms
    /// and scene panels).
    ///
    /// [`write_report`]: crate::write_report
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
            uncertainty_tag: mpn_data::seeds::TAG_UNCERTAINTY,
            shard: None,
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
        let bad =
            |what: &'static str, message: String| Err(EvalError::InvalidArgument { what, message });
        if self.episodes == 0 && !self.conditions.is_empty() {
            return bad("episodes", "must be at least 1".into());
        }
        if self.episodes as u64 > MAX_SCENARIO_INDEX {
            return bad("episodes", format!("at most {MAX_SCENARIO_INDEX}"));
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1".into());
        }
        if let Some((i, n)) = self.shard {
            if n == 0 || i >= n {
                return bad("shard", format!("part {i}/{n}: need 0 <= I < N"));
            }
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

pub(crate) fn check_image_size<P: Policy + ?Sized>(policy: &P, cam: &CameraConfig) -> Result<()> {
    let want = policy.image_size();
    let have = (cam.height as usize, cam.width as usize);
    if want != have {
        return Err(EvalError::InvalidArgument {
            what: "camera",
            message: format!(
                "the policy expects {}×{} images (H×W) but the camera renders {}×{}",
                want.0, want.1, have.0, have.1
            ),
        });
    }
    Ok(())
}

/// Ends the evaluation with [`EvalError::Interrupted`] when `bar` asks to stop.
fn stop_point(bar: &dyn Progress) -> Result<()> {
    if bar.stop_requested() {
        return Err(EvalError::Interrupted {
            message: "evaluation stopped before it finished; no report was written (rerun to evaluate again)".into(),
        });
    }
    Ok(())
}

pub(crate) fn policy_error(message: String) -> EvalError {
    EvalError::InvalidArgument {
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
    bar: &dyn Progress,
    ph: &mut Phases,
) -> Result<Vec<EpisodeRecord>> {
    let n = opts.episodes;
    let mut out = Vec::with_capacity(n);
    let mut start = 0;
    let mut number = 0;
    while start < n {
        stop_point(bar)?;
        let end = (start + opts.batch_size).min(n);
        let mine = opts.shard.is_none_or(|(i, parts)| number % parts == i);
        number += 1;
        if !mine {
            start = end;
            continue;
        }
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
    bar: &dyn Progress,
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
    bar: &dyn Progress,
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
    bar: &dyn Progress,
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
    let mut per_scene = Vec::new();
    // Each scene gives two observations.
    let per_call = (opts.batch_size / 2).max(1);
    let mut start = 0;
    let mut number = 0;
    while start < m {
        stop_point(bar)?;
        let end = (start + per_call).min(m);
        let mine = opts.shard.is_none_or(|(i, parts)| number % parts == i);
        number += 1;
        if !mine {
            start = end;
            continue;
        }
        let batch: Vec<(UncertaintyScenario, Vec<u8>)> = (start..end)
            .into_par_iter()
            .map(|i| {
                let s = uncertainty_scenario_in(
                    opts.uncertainty_tag,
                    opts.seed,
                    i as u64,
                    &opts.demo,
                    robot,
                )?;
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
        if opts.shard.is_some() {
            for (j, pair) in goals.chunks_exact(2).enumerate() {
                let finite = |g: &[[f32; 7]]| Some(goal_spread(g)).filter(|v| v.is_finite());
                per_scene.push(SceneSpread {
                    index: (start + j) as u64,
                    valid: finite(&pair[0]),
                    invalid: finite(&pair[1]),
                });
            }
        }
        bar.inc(obs.len() as u64);
        start = end;
    }
    Ok(UncertaintyReport::from_spreads(
        k, m, valid, invalid, non_finite, per_scene,
    ))
}

/// Evaluates `policy`: every condition of `opts.conditions` (`opts.episodes` scenarios
/// each), then the uncertainty test. `bar`'s length is set to the number of observations
/// and advanced as batches finish. Deterministic in `opts` for a deterministic policy
/// (timings aside).
pub fn evaluate<P: Policy + ?Sized>(
    policy: &P,
    opts: &EvalOptions,
    bar: &dyn Progress,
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
        bar.set_message(c.name().to_string());
        let records = run_condition(policy, opts, c, &robot, bar, &mut ph)?;
        conditions.push((c, summarize_condition(&records)));
        if opts.keep_episodes {
            episodes.extend(records);
        }
    }
    let condition_s = t0.elapsed().as_secs_f64();
    bar.set_message("uncertainty".to_string());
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
        shard: opts.shard.map(|(i, n)| [i, n]),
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
