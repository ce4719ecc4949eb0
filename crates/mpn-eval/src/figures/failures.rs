//! Animations of an evaluation's failed episodes: each scenario rebuilt from the report's
//! seed and the episode's condition and index, replayed with the policy, and animated.

use std::collections::BTreeMap;
use std::path::Path;

use mpn_sim::{execute, render, DemoConfig, Outcome, Robot};
use serde::{Deserialize, Serialize};

use super::rollout::rollout_gif;
use super::scene::{resized, SceneMarks};
use crate::evaluate::{check_image_size, policy_error};
use crate::policy::{Observation, Policy};
use crate::records::{failure_name, landed, EvalReport};
use crate::scenario::{scenario, EvalCondition};
use crate::{EvalError, Result};

/// Folder of the animations inside a report directory.
pub const FAILURES_DIR: &str = "failures";

/// Which failed episodes [`failure_gifs`] animates, and how.
#[derive(Clone, Debug, PartialEq)]
pub struct FailureGifOptions {
    /// Most animations per condition (its first failures, by index).
    pub per_condition: usize,
    /// Most animations in all.
    pub total: usize,
    /// Image size of the animation, pixels (the scene camera's view at this size).
    pub size: u32,
    /// The scripted demonstrator the evaluation rejected unsolvable scenes with (its
    /// [`crate::EvalOptions::demo`]): the scenarios are rebuilt with it.
    pub demo: DemoConfig,
}

impl Default for FailureGifOptions {
    /// The first 3 failures per condition, 8 in all, 256 px, the default demonstrator.
    fn default() -> Self {
        FailureGifOptions {
            per_condition: 3,
            total: 8,
            size: 256,
            demo: DemoConfig::default(),
        }
    }
}

/// One failed episode's animation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FailureGif {
    /// The episode's condition.
    pub condition: EvalCondition,
    /// Its index within the condition.
    pub index: u64,
    /// Its scene seed.
    pub scene_seed: u64,
    /// The command.
    pub sentence: String,
    /// The animation, relative to the report directory (`failures/shape-3.gif`).
    pub file: String,
    /// The failure the evaluation recorded (`wrong_bowl`, `missed_bowls`, …).
    pub failure: Option<String>,
    /// What the replay did, in words. For a deterministic policy it is what the
    /// evaluation recorded, up to float rounding: the replay asks for one observation at a
    /// time, the evaluation for batches.
    pub replayed: String,
}

/// What a replayed episode did relative to the scenario's `target`, in words.
fn replay_text(o: &Outcome, target: usize) -> String {
    let error = if landed(o) {
        format!(", {:.1} cm from the target centre", o.target_error_cm)
    } else {
        String::new()
    };
    match (o.landed_in, o.failure.as_ref()) {
        (Some(i), None) => format!("success: landed in the target, bowl {i}{error}"),
        (Some(i), _) => format!("landed in bowl {i}, not the target bowl {target}{error}"),
        (None, Some(f)) => format!(
            "{} (target bowl {target}){error}",
            failure_name(f).replace('_', " ")
        ),
        (None, None) => format!("did not land (target bowl {target})"),
    }
}

/// Animates the first failed episodes of `report` (at most `opts.per_condition` per
/// condition and `opts.total` in all) into `dir/failures/<condition>-<index>.gif`: each
/// scenario is rebuilt ([`scenario`] with the report's seed), the policy acts on the
/// report's camera image and the recorded command as in the evaluation, and the rollout
/// is drawn by [`rollout_gif`]
/// with the target marked and the command and outcome as caption. Returns the animations
/// in report order.
pub fn failure_gifs<P: Policy + ?Sized>(
    policy: &P,
    report: &EvalReport,
    dir: &Path,
    opts: &FailureGifOptions,
) -> Result<Vec<FailureGif>> {
    let mut per: BTreeMap<EvalCondition, usize> = BTreeMap::new();
    let picked: Vec<_> = report
        .episodes
        .iter()
        .filter(|e| !e.success)
        .filter(|e| {
            let n = per.entry(e.condition).or_default();
            *n += 1;
            *n <= opts.per_condition
        })
        .take(opts.total)
        .collect();
    if picked.is_empty() {
        return Ok(Vec::new());
    }
    check_image_size(policy, &report.camera)?;
    let robot = Robot::ur5()?;
    let folder = dir.join(FAILURES_DIR);
    std::fs::create_dir_all(&folder).map_err(|e| EvalError::io(&folder, e))?;
    let camera = resized(&report.camera, opts.size.clamp(64, 1024));
    let mut out = Vec::with_capacity(picked.len());
    for e in picked {
        let s = scenario(e.condition, report.seed, e.index, &opts.demo, &robot)?;
        if s.scene.seed != e.scene_seed {
            return Err(EvalError::InvalidArgument {
                what: "demo",
                message: format!(
                    "{} #{} rebuilds scene seed {}, but the report recorded {}: the \
                     evaluation used another demonstrator configuration",
                    e.condition, e.index, s.scene.seed, e.scene_seed
                ),
            });
        }
        let image = render(&s.scene, &report.camera).into_raw();
        let obs = [Observation {
            image: &image,
            sentence: &e.sentence,
            start_joints: s.scene.start_joints,
        }];
        let action = policy
            .act(&obs)?
            .into_iter()
            .next()
            .ok_or_else(|| policy_error("act returned no action".into()))?;
        let outcome = execute(&robot, &s.scene, &action.trajectory, action.dt);
        let replayed = replay_text(&outcome, s.scene.target);
        let file = format!("{FAILURES_DIR}/{}-{}.gif", e.condition, e.index);
        let caption = [
            format!("{} #{}: \"{}\"", e.condition, e.index, e.sentence),
            replayed.clone(),
        ];
        let marks = SceneMarks {
            target: Some(s.scene.target),
            landing: outcome
                .landing
                .iter()
                .all(|v| v.is_finite())
                .then_some(outcome.landing),
        };
        rollout_gif(
            &dir.join(&file),
            &robot,
            &s.scene,
            &camera,
            &action.trajectory,
            action.dt,
            &marks,
            &caption,
        )?;
        out.push(FailureGif {
            condition: e.condition,
            index: e.index,
            scene_seed: e.scene_seed,
            sentence: e.sentence.clone(),
            file,
            failure: e.failure.clone(),
            replayed,
        });
    }
    Ok(out)
}
