//! One typed command in one scene: sentence checks, which bowls the words name, and the
//! execution behind `cargo xtask run`.

use mpn_sim::{execute, render, CameraConfig, Color, Outcome, Robot, Scene, Shape, Size};
use serde::{Deserialize, Serialize};

use crate::evaluate::{check_image_size, policy_error};
use crate::policy::WordCorrection;
use crate::policy::{Observation, Policy};
use crate::reading::{parse_target, unknown_feature_words, NamedTarget, UnknownFeatureWord};
use crate::records::failure_name;
use crate::stats::goal_spread;
use crate::{EvalError, Result};

/// Longest command accepted, in words.
pub const MAX_SENTENCE_WORDS: usize = 64;
/// Longest command accepted, in characters (before normalization).
pub const MAX_SENTENCE_CHARS: usize = 2048;

fn bad_sentence(message: String) -> EvalError {
    EvalError::InvalidArgument {
        what: "sentence",
        message,
    }
}

/// The form of a typed command the policy sees: lowercase, ASCII punctuation replaced by
/// spaces, words separated by single spaces (what the instruction generator produces).
///
/// Errors (never a panic): more than `MAX_SENTENCE_CHARS` (2048) characters; a control
/// character other than whitespace (tabs and newlines count as spaces); nothing left
/// after normalization (empty, whitespace or punctuation only); more than
/// [`MAX_SENTENCE_WORDS`] words. Anything else — non-ASCII letters, emoji, made-up words —
/// is passed on; the policy reports words outside its vocabulary in
/// [`crate::policy::Action::unknown_words`].
pub fn normalize_sentence(s: &str) -> Result<String> {
    let chars = s.chars().count();
    if chars > MAX_SENTENCE_CHARS {
        return Err(bad_sentence(format!(
            "the sentence is {chars} characters long; at most {MAX_SENTENCE_CHARS} are accepted"
        )));
    }
    if let Some((i, c)) = s
        .chars()
        .enumerate()
        .find(|(_, c)| c.is_control() && !c.is_whitespace())
    {
        return Err(bad_sentence(format!(
            "the sentence contains the control character U+{:04X} at character {i}",
            c as u32
        )));
    }
    let cleaned: String = s
        .chars()
        .map(|c| if c.is_ascii_punctuation() { ' ' } else { c })
        .collect::<String>()
        .to_lowercase();
    let words: Vec<&str> = cleaned.split_whitespace().collect();
    if words.is_empty() {
        return Err(bad_sentence(
            "the sentence is empty (nothing but whitespace or punctuation); type a command such as \"put the cube in the red bowl\"".into(),
        ));
    }
    if words.len() > MAX_SENTENCE_WORDS {
        return Err(bad_sentence(format!(
            "the sentence has {} words; at most {MAX_SENTENCE_WORDS} are accepted",
            words.len()
        )));
    }
    Ok(words.join(" "))
}

/// One bowl, as `xtask scene` and `xtask run` print it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BowlInfo {
    /// Index in the scene.
    pub index: usize,
    /// `small` or `large`.
    pub size: Size,
    /// `round` or `square`.
    pub shape: Shape,
    /// `red`, `green`, `blue`, `yellow` or `pink`.
    pub color: Color,
    /// Centre x, metres (robot base frame).
    pub x: f64,
    /// Centre y, metres.
    pub y: f64,
    /// Rotation about z, radians.
    pub yaw: f64,
}

/// A scene in plain data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneInfo {
    /// The scene seed.
    pub seed: u64,
    /// The bowls.
    pub bowls: Vec<BowlInfo>,
    /// The bowl the sampler chose as target (what a generated command would name).
    pub target: usize,
    /// Arm start configuration, radians.
    pub start_joints: [f64; 6],
}

impl SceneInfo {
    /// The plain-data form of `scene`.
    pub fn of(scene: &Scene) -> Self {
        SceneInfo {
            seed: scene.seed,
            bowls: bowl_infos(scene),
            target: scene.target,
            start_joints: scene.start_joints,
        }
    }
}

fn bowl_infos(scene: &Scene) -> Vec<BowlInfo> {
    scene
        .bowls
        .iter()
        .enumerate()
        .map(|(index, b)| BowlInfo {
            index,
            size: b.kind.size,
            shape: b.kind.shape,
            color: b.kind.color,
            x: b.x,
            y: b.y,
            yaw: b.yaw,
        })
        .collect()
}

/// What one command did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandOutcome {
    /// The scene seed.
    pub seed: u64,
    /// The command as the policy saw it ([`normalize_sentence`]).
    pub sentence: String,
    /// What its words name.
    pub named: NamedTarget,
    /// Bowls that fit the named features.
    pub matching_bowls: Vec<usize>,
    /// The one bowl that fits, when exactly one does.
    pub intended: Option<usize>,
    /// Bowl the cube rests in.
    pub landed_in: Option<usize>,
    /// Plan-view position where the cube ended, metres (`mpn_sim::Outcome::landing`: its
    /// resting point; the TCP at the last sample when it was never released, at the
    /// start for a rejected trajectory; `null` if not finite).
    pub landing_xy: Option<[f64; 2]>,
    /// `landed_in == intended` when a single bowl is intended, else `null`.
    pub success: Option<bool>,
    /// Why the episode failed relative to the scene's sampled target (`mpn_sim::Failure`
    /// tag), if it did; see `failure_detail`.
    pub failure: Option<String>,
    /// Human-readable failure.
    pub failure_detail: Option<String>,
    /// The goal of the deterministic pass (joint units).
    pub goal: [f32; 7],
    /// [`crate::goal_spread`] over `mc_samples` stochastic passes (`null` with 0 passes).
    pub goal_std: Option<f64>,
    /// Stochastic passes.
    pub mc_samples: usize,
    /// Words outside the policy's vocabulary.
    pub unknown_words: Vec<String>,
    /// Typos the policy corrected before reading the command (`pinkk` → `pink`).
    pub corrected_words: Vec<WordCorrection>,
    /// Words past the policy's sentence length, which it did not read.
    pub dropped_words: Vec<String>,
    /// Unknown words where a bowl feature would be, with near known feature words.
    pub unknown_feature_words: Vec<UnknownFeatureWord>,
    /// The policy's calibrated goal-spread threshold (e.g. the 95th percentile over valid
    /// commands), if it has one.
    pub spread_threshold: Option<f64>,
    /// `goal_std > spread_threshold`: the policy is unsure what was meant (`null` without a
    /// threshold or without MC passes).
    pub uncertain: Option<bool>,
    /// The command was not executed because it was uncertain and the caller asked to
    /// refuse uncertain commands.
    pub refused: bool,
    /// The bowls.
    pub bowls: Vec<BowlInfo>,
    /// The trajectory the policy gave: one row per sample, 6 joint angles (rad) and the
    /// gripper (executed unless `refused`).
    pub trajectory: Vec<[f32; 7]>,
    /// Its sample period, seconds.
    pub dt: f64,
    /// The physics outcome (not serialized).
    #[serde(skip)]
    pub outcome: Option<Outcome>,
}

/// Executes one typed command in `scene`.
///
/// The sentence is normalized ([`normalize_sentence`]; its errors are returned) and must
/// name a bowl (a colour, size or shape word or a container noun from the task vocabulary)
/// — otherwise `InvalidArgument`. A command whose features fit no bowl of the scene is
/// executed anyway (that is what the uncertainty estimate is for). The image is rendered
/// with `camera`; the trajectory comes from [`Policy::act`], the spread from
/// `mc_samples` passes of [`Policy::sample_goals`], the outcome from
/// [`mpn_sim::execute`] (whose `failure` is relative to `scene.target`, so for success the
/// JSON's `success`, relative to the single fitting bowl, is the one to read).
pub fn run_command<P: Policy + ?Sized>(
    policy: &P,
    robot: &Robot,
    scene: &Scene,
    camera: &CameraConfig,
    sentence: &str,
    mc_samples: usize,
) -> Result<CommandOutcome> {
    let opts = CommandOptions {
        mc_samples,
        refuse_uncertain: false,
    };
    run_command_with(policy, robot, scene, camera, sentence, &opts)
}

/// How [`run_command_with`] runs a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CommandOptions {
    /// Stochastic passes for the goal spread (0: none).
    pub mc_samples: usize,
    /// Do not execute a command whose spread exceeds the policy's calibrated threshold
    /// ([`CommandOutcome::refused`]).
    pub refuse_uncertain: bool,
}

/// [`run_command`] with [`CommandOptions`]. The words are read after the policy's typo
/// corrections (so `pinkk` counts as `pink` in `matching_bowls`).
pub fn run_command_with<P: Policy + ?Sized>(
    policy: &P,
    robot: &Robot,
    scene: &Scene,
    camera: &CameraConfig,
    sentence: &str,
    opts: &CommandOptions,
) -> Result<CommandOutcome> {
    let mc_samples = opts.mc_samples;
    let sentence = normalize_sentence(sentence)?;
    let named = parse_target(&sentence);
    if !named.names_bowl() {
        return Err(bad_sentence(format!(
            "\"{sentence}\" names no bowl: it has no colour, size or shape word and no container noun (bowl, basin, dish, …); try e.g. \"put the cube in the red bowl\""
        )));
    }
    check_image_size(policy, camera)?;
    let image = render(scene, camera).into_raw();
    let obs = [Observation {
        image: &image,
        sentence: &sentence,
        start_joints: scene.start_joints,
    }];
    let action = policy
        .act(&obs)?
        .into_iter()
        .next()
        .ok_or_else(|| policy_error("act returned no action".into()))?;
    let goal_std = if mc_samples > 0 {
        let goals = policy.sample_goals(&obs, mc_samples)?;
        let g = goals
            .first()
            .ok_or_else(|| policy_error("sample_goals returned nothing".into()))?;
        Some(goal_spread(g)).filter(|v| v.is_finite())
    } else {
        None
    };
    let spread_threshold = policy.spread_threshold();
    let uncertain = goal_std.zip(spread_threshold).map(|(s, t)| s > t);
    let refused = opts.refuse_uncertain && uncertain == Some(true);
    // What the policy read: the corrected words, minus what it dropped.
    let read: String = sentence
        .split(' ')
        .map(|w| {
            action
                .corrected_words
                .iter()
                .find(|c| c.from == w)
                .map_or(w, |c| c.to.as_str())
        })
        .collect::<Vec<_>>()
        .join(" ");
    let named = if action.corrected_words.is_empty() {
        named
    } else {
        parse_target(&read)
    };
    let unknown_feature_words = unknown_feature_words(&read, &action.unknown_words);
    let outcome = if refused {
        None
    } else {
        Some(execute(robot, scene, &action.trajectory, action.dt))
    };
    let matching_bowls = named.matching(scene);
    let intended = (matching_bowls.len() == 1).then(|| matching_bowls[0]);
    let landing_xy = outcome
        .as_ref()
        .filter(|o| o.landing.iter().all(|v| v.is_finite()))
        .map(|o| [o.landing[0], o.landing[1]]);
    let landed_in = outcome.as_ref().and_then(|o| o.landed_in);
    let failure = outcome.as_ref().and_then(|o| o.failure.as_ref());
    Ok(CommandOutcome {
        seed: scene.seed,
        sentence,
        named,
        intended,
        landed_in,
        landing_xy,
        success: intended.filter(|_| !refused).map(|i| landed_in == Some(i)),
        failure: failure.map(|f| failure_name(f).to_string()),
        failure_detail: failure.map(|f| f.to_string()),
        matching_bowls,
        goal: action.goal,
        goal_std,
        mc_samples,
        unknown_words: action.unknown_words,
        corrected_words: action.corrected_words,
        dropped_words: action.dropped_words,
        unknown_feature_words,
        spread_threshold,
        uncertain,
        refused,
        bowls: bowl_infos(scene),
        trajectory: action.trajectory,
        dt: action.dt,
        outcome,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalization() {
        assert_eq!(
            normalize_sentence("  Put the Cube, in the RED bowl!\t").unwrap(),
            "put the cube in the red bowl"
        );
        assert!(normalize_sentence("").is_err());
        assert!(normalize_sentence(" \n\t ").is_err());
        assert!(normalize_sentence("?!.").is_err());
        assert!(normalize_sentence("red\u{7}bowl").is_err());
        assert!(normalize_sentence(&"bowl ".repeat(10_000)).is_err());
        assert!(normalize_sentence(&"w ".repeat(65)).is_err());
        assert_eq!(normalize_sentence("🥣 red bowl").unwrap(), "🥣 red bowl");
    }
}
