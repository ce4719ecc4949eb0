//! Evaluation of any policy in the binning world, with no tensor code: the [`Policy`] seam
//! (observation → joint trajectory, MC goal samples), seeded [`scenario`]s per
//! [`EvalCondition`] that never meet a training scene, physics rollouts ([`evaluate`]),
//! success rates with Wilson intervals and target errors ([`stats`]), MC-dropout
//! uncertainty as a detector of invalid commands (AUROC), reports and figures
//! ([`write_report`], [`figures`]), and single typed commands ([`run_command`]).
//!
//! Anything that maps an image and a sentence to a 7-channel joint trajectory can be
//! evaluated: the trained MPN (`mpn-train`'s `MpnPolicy`), the scripted demonstrator
//! ([`ScriptedPolicy`]), or a policy from another framework behind the trait. Long runs report progress through
//! [`mpn_data::Progress`].

mod command;
mod error;
mod evaluate;
pub mod figures;
mod merge;
pub mod plot;
mod policy;
mod reading;
mod records;
mod report;
mod scenario;
mod scripted;
pub mod stats;

pub use command::{
    normalize_sentence, run_command, run_command_with, BowlInfo, CommandOptions, CommandOutcome,
    SceneInfo, MAX_SENTENCE_WORDS,
};
pub use error::{EvalError, Result};
pub use evaluate::{
    evaluate, evaluate_condition, evaluate_uncertainty, EvalOptions, DEFAULT_UNCERTAINTY_SCENES,
    EVAL_VERSION,
};
pub use figures::{
    annotated_scene, failure_gifs, rollout_gif, scene_figure, trajectory_figure, FailureGif,
    FailureGifOptions, SceneMarks, GIF_FRAMES,
};
pub use merge::merge_reports;
pub use policy::{Action, Observation, Policy, WordCorrection};
pub use reading::{
    near_feature_words, nearest_bowl_colors, parse_target, unknown_feature_words, NamedTarget,
    ReadingSource, UnknownFeatureWord, WordReading, AMBIGUOUS_COLOR_RATIO,
};
pub use records::{
    failure_name, landed, summarize_condition, ConditionMap, ConditionReport, EpisodeRecord,
    EvalReport, SceneSpread, Timing, UncertaintyReport,
};
pub use report::{write_report, write_report_with, ReportFiles};
pub use scenario::{
    scenario, uncertainty_scenario, uncertainty_scenario_in, EvalCondition, Scenario,
    UncertaintyScenario, MAX_SCENARIO_ATTEMPTS,
};
pub use scripted::ScriptedPolicy;
pub use stats::goal_spread;
