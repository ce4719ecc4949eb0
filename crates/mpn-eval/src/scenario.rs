//! Evaluation conditions and their seeded scenarios (scene + command), disjoint from every
//! training and validation scene.

use mpn_sim::{
    first_solvable_scene, sample_invalid_scene, sample_scene, BowlKind, Condition, DemoConfig,
    Demonstration, Robot, Scene, SceneSpec, SimError,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use mpn_data::condition_code;
use mpn_data::instruct::{describe, describe_absent, describe_with_typo, Instruction, Split};
use mpn_data::seeds::{
    scenario_seed, MAX_SCENARIO_INDEX, STREAM_COMMAND, STREAM_INVALID, TAG_SIX_BOWLS, TAG_TYPOS,
    TAG_UNCERTAINTY,
};

use crate::{EvalError, Result};

/// Most scene samples tried for one evaluation scenario (placement failures and scenes the
/// scripted demonstrator cannot solve are resampled, as in training data generation).
pub const MAX_SCENARIO_ATTEMPTS: u32 = mpn_sim::MAX_SCENE_ATTEMPTS;

/// An evaluation condition: how scenes are sampled and how the target is named.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum EvalCondition {
    /// Only the target has its colour (plus a twin matching it in size and shape); the
    /// command names only the colour. Training vocabulary.
    #[serde(rename = "color")]
    Color,
    /// Only the target has its size; the command names only the size.
    #[serde(rename = "size")]
    Size,
    /// Only the target has its shape; the command names only the shape.
    #[serde(rename = "shape")]
    Shape,
    /// Unconditioned 3–5-bowl scenes, the target named by a minimal identifying feature set,
    /// with at least one held-out word or template in every command.
    #[serde(rename = "heldout_words")]
    HeldOutWords,
    /// Unconditioned 3–5-bowl scenes, the target named by a minimal identifying feature set
    /// in training vocabulary, with one feature word misspelled by one random character
    /// edit that is not itself a word ([`mpn_data::instruct::describe_with_typo`]).
    #[serde(rename = "typos")]
    Typos,
    /// Unconditioned scenes with six bowls (one more than any training scene), minimal
    /// naming, training vocabulary.
    #[serde(rename = "six_bowls")]
    SixBowls,
}

impl EvalCondition {
    /// Every condition, in report order.
    pub const ALL: [EvalCondition; 6] = [
        EvalCondition::Color,
        EvalCondition::Size,
        EvalCondition::Shape,
        EvalCondition::HeldOutWords,
        EvalCondition::Typos,
        EvalCondition::SixBowls,
    ];

    /// The three feature conditions of the paper's test.
    pub const FEATURES: [EvalCondition; 3] = [
        EvalCondition::Color,
        EvalCondition::Size,
        EvalCondition::Shape,
    ];

    /// The JSON key: `color`, `size`, `shape`, `heldout_words`, `typos`, `six_bowls`.
    pub fn name(self) -> &'static str {
        match self {
            EvalCondition::Color => "color",
            EvalCondition::Size => "size",
            EvalCondition::Shape => "shape",
            EvalCondition::HeldOutWords => "heldout_words",
            EvalCondition::Typos => "typos",
            EvalCondition::SixBowls => "six_bowls",
        }
    }

    /// Inverse of [`EvalCondition::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The bowl feature that tells the target apart (`None` for unconditioned scenes).
    pub fn feature(self) -> Option<Condition> {
        match self {
            EvalCondition::Color => Some(Condition::Color),
            EvalCondition::Size => Some(Condition::Size),
            EvalCondition::Shape => Some(Condition::Shape),
            EvalCondition::HeldOutWords | EvalCondition::Typos | EvalCondition::SixBowls => None,
        }
    }

    /// Vocabulary part the commands use.
    pub fn split(self) -> Split {
        match self {
            EvalCondition::HeldOutWords => Split::HeldOut,
            _ => Split::Train,
        }
    }

    /// The scene distribution.
    pub fn scene_spec(self) -> SceneSpec {
        match self {
            EvalCondition::SixBowls => SceneSpec::six_bowls(None),
            _ => match self.feature() {
                Some(c) => SceneSpec::conditioned(c),
                None => SceneSpec::default(),
            },
        }
    }

    /// The `eval_seed` tag: [`condition_code`] of the feature for the feature conditions
    /// (1 colour, 2 size, 3 shape), 0 for held-out words, 4 for six bowls, 6 for typos
    /// (5 is the uncertainty scenes').
    pub fn tag(self) -> u8 {
        match self {
            EvalCondition::SixBowls => TAG_SIX_BOWLS,
            EvalCondition::Typos => TAG_TYPOS,
            _ => condition_code(self.feature()),
        }
    }
}

impl std::fmt::Display for EvalCondition {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for EvalCondition {
    type Err = EvalError;
    fn from_str(s: &str) -> Result<Self> {
        Self::from_name(s).ok_or_else(|| EvalError::InvalidArgument {
            what: "condition",
            message: format!(
                "unknown condition `{s}`; expected one of {}",
                Self::ALL.map(|c| c.name()).join(", ")
            ),
        })
    }
}

/// One evaluation episode's setup.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Its condition.
    pub condition: EvalCondition,
    /// Index within the condition (`0..episodes`).
    pub index: u64,
    /// The scene (`scene.seed` is the seed that worked, `scene.target` the named bowl).
    pub scene: Scene,
    /// The command naming `scene.target`.
    pub instruction: Instruction,
    /// The scripted demonstration of the scene (proof that it is solvable; the oracle's
    /// answer in tests).
    pub demo: Demonstration,
    /// Scene samples rejected before this one.
    pub resampled: u32,
}

fn check_index(index: u64) -> Result<()> {
    if index > MAX_SCENARIO_INDEX {
        return Err(EvalError::InvalidArgument {
            what: "index",
            message: format!("scenario index {index} exceeds {MAX_SCENARIO_INDEX}"),
        });
    }
    Ok(())
}

/// The error of a scenario that found no solvable scene (or of a scene error that is not
/// a reason to resample), with the scenario named.
fn exhausted(what: &str, index: u64, e: SimError) -> EvalError {
    match e {
        SimError::NoSolvableScene { attempts, last } => EvalError::InvalidArgument {
            what: "scenario",
            message: format!(
                "{what} scenario {index}: no solvable scene in {attempts} attempts (last error: {last})"
            ),
        },
        other => other.into(),
    }
}

/// Scenario `index` of `condition` for the evaluation seed `seed`, deterministic in
/// `(condition, seed, index, demo)`.
///
/// Attempt `k = 0, 1, …` samples `condition.scene_spec()` with
/// [`scenario_seed`]`(seed, condition.tag(), index, k)` and keeps the first scene that can
/// be placed and that the scripted demonstrator solves with `demo` (so evaluation scenes
/// come from the same distribution as training scenes). The command is
/// [`describe`]`(kinds, target, condition.feature(), condition.split(), rng)` with a
/// ChaCha8 rng seeded by the scene seed.
pub fn scenario(
    condition: EvalCondition,
    seed: u64,
    index: u64,
    demo: &DemoConfig,
    robot: &Robot,
) -> Result<Scenario> {
    check_index(index)?;
    let spec = condition.scene_spec();
    let solved = first_solvable_scene(
        robot,
        demo,
        |attempt| scenario_seed(seed, condition.tag(), index, attempt),
        |s| Ok((sample_scene(s, &spec)?, ())),
    )
    .map_err(|e| exhausted(condition.name(), index, e))?;
    let scene = solved.scene;
    let mut rng = ChaCha8Rng::seed_from_u64(scene.seed);
    rng.set_stream(STREAM_COMMAND);
    let instruction = match condition {
        EvalCondition::Typos => describe_with_typo(&scene.kinds(), scene.target, &mut rng)?.0,
        _ => describe(
            &scene.kinds(),
            scene.target,
            condition.feature(),
            condition.split(),
            &mut rng,
        )?,
    };
    Ok(Scenario {
        condition,
        index,
        scene,
        instruction,
        demo: solved.demo,
        resampled: solved.resampled,
    })
}

/// A scene with a valid command and an invalid one (naming a kind absent from the scene).
#[derive(Clone, Debug, PartialEq)]
pub struct UncertaintyScenario {
    /// Index (`0..scenes`).
    pub index: u64,
    /// The scene (unconditioned, 3–5 bowls; `scene.target` is what the valid command names).
    pub scene: Scene,
    /// The bowl kind the invalid command names (a near miss of the target when possible).
    pub absent: BowlKind,
    /// Command naming the target with a minimal feature set, training vocabulary.
    pub valid: Instruction,
    /// Command naming `absent` ([`describe_absent`]), training vocabulary.
    pub invalid: Instruction,
    /// The scripted demonstration for the valid command.
    pub demo: Demonstration,
}

/// Uncertainty scenario `index` for the evaluation seed `seed`: attempt `k` samples
/// [`sample_invalid_scene`] (default spec) with
/// [`scenario_seed`]`(seed, TAG_UNCERTAINTY, index, k)`, keeping the first scene the
/// demonstrator solves; the valid and invalid commands come from two ChaCha8 streams of the
/// scene seed.
pub fn uncertainty_scenario(
    seed: u64,
    index: u64,
    demo: &DemoConfig,
    robot: &Robot,
) -> Result<UncertaintyScenario> {
    uncertainty_scenario_in(TAG_UNCERTAINTY, seed, index, demo, robot)
}

/// [`uncertainty_scenario`] in the seed domain `tag` (e.g.
/// [`mpn_data::seeds::TAG_CALIBRATION`]: scenes that calibrate a policy's spread threshold
/// and never meet an evaluation's uncertainty scenes).
pub fn uncertainty_scenario_in(
    tag: u8,
    seed: u64,
    index: u64,
    demo: &DemoConfig,
    robot: &Robot,
) -> Result<UncertaintyScenario> {
    check_index(index)?;
    let spec = SceneSpec::default();
    let solved = first_solvable_scene(
        robot,
        demo,
        |attempt| scenario_seed(seed, tag, index, attempt),
        |s| sample_invalid_scene(s, &spec),
    )
    .map_err(|e| exhausted("uncertainty", index, e))?;
    let (scene, absent) = (solved.scene, solved.extra);
    let kinds = scene.kinds();
    let mut rng = ChaCha8Rng::seed_from_u64(scene.seed);
    rng.set_stream(STREAM_COMMAND);
    let valid = describe(&kinds, scene.target, None, Split::Train, &mut rng)?;
    let mut rng = ChaCha8Rng::seed_from_u64(scene.seed);
    rng.set_stream(STREAM_INVALID);
    let invalid = describe_absent(&kinds, absent, Split::Train, &mut rng)?;
    Ok(UncertaintyScenario {
        index,
        scene,
        absent,
        valid,
        invalid,
        demo: solved.demo,
    })
}
