//! One episode: a scene the scripted demonstrator solves, its demonstration, the camera
//! image and the commands naming the target, deterministic in the dataset config and the
//! episode index.

use mpn_sim::{
    first_solvable_scene, render, sample_scene, Condition, Demonstration, Robot, Scene, SimError,
    SolvedScene,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::instruct::{describe, Instruction, Split};
use crate::seeds::{scene_seed, stream_seed, STREAM_CONDITION, STREAM_HELD_OUT, STREAM_SENTENCE};
use crate::{DataError, DataSplit, DatasetConfig, Result};

/// One generated episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Global episode index.
    pub index: usize,
    /// Train or validation.
    pub split: DataSplit,
    /// The feature condition of the scene (`None`: unconditioned).
    pub condition: Option<Condition>,
    /// The scene (its `seed` is the scene seed that worked).
    pub scene: Scene,
    /// The scripted demonstration (`config.demo.steps` rows).
    pub demo: Demonstration,
    /// The camera image, H × W × 3 bytes.
    pub image: Vec<u8>,
    /// The command, train vocabulary.
    pub instruction: Instruction,
    /// Validation episodes: a command using held-out words or templates.
    pub held_out: Option<Instruction>,
    /// Failed scene samples before this one (0 when the first demonstration worked).
    pub resampled: u32,
}

/// Generates episode `index` of the dataset `cfg` (deterministic in `cfg` and `index`).
///
/// The condition is drawn uniformly from {none, colour, size, shape}; the scene is sampled
/// with [`crate::seeds::scene_seed`]`(cfg.seed, index, k)` for attempts `k = 0, 1, …` until
/// the scripted demonstration succeeds (scene sampling and IK failures move on to the next
/// attempt; at most [`mpn_sim::MAX_SCENE_ATTEMPTS`], see [`first_solvable_scene`]); the
/// image is rendered with `cfg.camera`; the command names the target as [`describe`] does.
pub fn generate_episode(cfg: &DatasetConfig, robot: &Robot, index: usize) -> Result<Episode> {
    let base = stream_seed(cfg.seed, index as u64);
    let mut rng = ChaCha8Rng::seed_from_u64(base);
    rng.set_stream(STREAM_CONDITION);
    let condition = [
        None,
        Some(Condition::Color),
        Some(Condition::Size),
        Some(Condition::Shape),
    ][rng.random_range(0..4usize)];
    let spec = cfg.scene_spec(condition);
    let solved = first_solvable_scene(
        robot,
        &cfg.demo,
        |attempt| scene_seed(cfg.seed, index as u64, attempt),
        |seed| Ok((sample_scene(seed, &spec)?, ())),
    );
    let SolvedScene {
        scene,
        demo,
        resampled,
        ..
    } = match solved {
        Ok(s) => s,
        Err(SimError::NoSolvableScene { attempts, last }) => {
            return Err(DataError::InvalidArgument {
                what: "config",
                message: format!(
                    "episode {index}: no demonstrable scene in {attempts} attempts (last error: {last})"
                ),
            })
        }
        Err(e) => return Err(e.into()),
    };
    let image = render(&scene, &cfg.camera).into_raw();
    let kinds = scene.kinds();
    let mut rng = ChaCha8Rng::seed_from_u64(base);
    rng.set_stream(STREAM_SENTENCE);
    let instruction = describe(&kinds, scene.target, condition, Split::Train, &mut rng)?;
    let split = cfg.split_of(index);
    let held_out = match split {
        DataSplit::Train => None,
        DataSplit::Validation => {
            let mut rng = ChaCha8Rng::seed_from_u64(base);
            rng.set_stream(STREAM_HELD_OUT);
            Some(describe(
                &kinds,
                scene.target,
                condition,
                Split::HeldOut,
                &mut rng,
            )?)
        }
    };
    Ok(Episode {
        index,
        split,
        condition,
        scene,
        demo,
        image,
        instruction,
        held_out,
        resampled,
    })
}
