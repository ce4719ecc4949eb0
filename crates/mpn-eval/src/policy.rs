//! The `Policy` seam: observation (image, sentence, start joints) → joint trajectory.
//!
//! Evaluation, `xtask run` and the reports only see this trait, so they work the same for
//! the trained MPN (`mpn_train::MpnPolicy`), a scripted oracle in tests, or any
//! future model.

use crate::Result;

/// What a policy observes in one episode.
#[derive(Clone, Debug)]
pub struct Observation<'a> {
    /// Camera image, H × W × 3 u8, row-major (as `mpn_sim::to_hwc` gives it).
    pub image: &'a [u8],
    /// The typed command.
    pub sentence: &'a str,
    /// Arm start configuration, radians (the gripper starts closed, 1.0).
    pub start_joints: [f64; 6],
}

/// An unknown word the policy read as a vocabulary word (typo tolerance).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct WordCorrection {
    /// The word as typed.
    pub from: String,
    /// What the policy read.
    pub to: String,
}

/// A policy's answer for one observation.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Action {
    /// Joint trajectory: T rows of 6 joints + gripper, in joint units.
    pub trajectory: Vec<[f32; 7]>,
    /// Sample period, seconds.
    pub dt: f64,
    /// The DMP goal the trajectory converges to (joint units).
    pub goal: [f32; 7],
    /// Words of the sentence that are not in the vocabulary (reported, not fatal).
    pub unknown_words: Vec<String>,
    /// Unknown words the policy read as vocabulary words (typos it corrected).
    pub corrected_words: Vec<WordCorrection>,
    /// Words past the policy's sentence length, which it did not read.
    pub dropped_words: Vec<String>,
}

/// Maps observations to trajectories, batched.
pub trait Policy: Sync {
    /// Image size (height, width) the policy expects.
    fn image_size(&self) -> (usize, usize);

    /// Deterministic actions (dropout off), one per observation.
    fn act(&self, obs: &[Observation<'_>]) -> Result<Vec<Action>>;

    /// Goals of `passes` stochastic forward passes (dropout on) per observation:
    /// `result[i][k]` is pass `k` for observation `i`. Policies without stochasticity
    /// return the same goal `passes` times.
    fn sample_goals(&self, obs: &[Observation<'_>], passes: usize) -> Result<Vec<Vec<[f32; 7]>>>;

    /// A calibrated threshold on the goal spread ([`crate::goal_spread`] of
    /// [`Policy::sample_goals`]) above which the policy is unsure what a command means
    /// (e.g. the 95th percentile over valid commands); `None` when it has none.
    fn spread_threshold(&self) -> Option<f64> {
        None
    }
}
