//! Datasets of demonstrations: generation ([`generate`], [`merge`]), the on-disk format
//! ([`Manifest`]) and the reader ([`Dataset::open`]).
//!
//! An episode is a sampled scene ([`mpn_sim::sample_scene`]), the scripted demonstration
//! for it ([`mpn_sim::demonstrate`]), the camera image ([`mpn_sim::render`]) and a command
//! naming the target ([`crate::instruct::describe`]). Episode `i` of a dataset with seed
//! `s` depends only on `(s, i)` and the [`DatasetConfig`], never on how generation was
//! split over shards, processes or machines: its scene seed is [`episode_seed`]`(s, i)`
//! (or [`scene_seed`]`(s, i, k)` after `k` failed demonstrations), and its condition and
//! sentences come from ChaCha8 streams of that seed.
//!
//! A dataset directory holds `manifest.json` (the [`Manifest`]) and, per shard `k`,
//! `shard-0000k.safetensors` (the tensors), `shard-0000k.sentences.jsonl` (one
//! [`SentenceRecord`] per line) and `shard-0000k.done.json` (the [`ShardRecord`] that
//! marks the shard complete; generation bookkeeping, readers ignore it). The format is
//! described in `docs/dataset.md`.

use mpn_sim::{CameraConfig, Condition, DemoConfig, SceneSpec};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::{Result, TrainError};

mod format;
mod generate;
mod read;

pub use format::{
    ImageInfo, Manifest, SentenceRecord, ShardEntry, ShardRecord, SplitCounts, SplitCountsPair,
    TensorSpec,
};
pub use generate::{generate, generate_episode, merge, Episode, GenOptions, GenReport};
pub use read::{Dataset, EpisodeBatch};

/// `format` field of every manifest.
pub const FORMAT: &str = "mpn-dataset";
/// Version of the on-disk format (file layout, tensor names, dtypes, shapes).
pub const FORMAT_VERSION: u32 = 1;
/// Version of the episode generator (seeding, resampling, condition sampling). Bump it
/// whenever the same config would produce different data.
pub const GENERATOR_VERSION: u32 = 1;
/// Names of the 7 channels of `joints`: the six arm joints, then the gripper (1 closed …
/// 0 open).
pub const DOF_NAMES: [&str; 7] = [
    "shoulder_pan",
    "shoulder_lift",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
    "gripper",
];
/// Rows of the padded `bowls` tensor (= [`mpn_sim::MAX_BOWLS`]).
pub const BOWL_ROWS: usize = mpn_sim::MAX_BOWLS;
/// Columns of the `bowls` tensor: x, y, yaw, size, shape, colour.
pub const BOWL_COLS: usize = 6;
/// Most scene samples tried for one episode before generation fails.
pub const MAX_ATTEMPTS: u32 = 64;

/// Training or validation part of a dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DataSplit {
    /// Episodes `0..train_episodes`.
    Train,
    /// Episodes `train_episodes..train_episodes + validation_episodes`.
    Validation,
}

impl DataSplit {
    /// The `split` tensor's code: 0 train, 1 validation.
    pub fn code(self) -> u8 {
        match self {
            DataSplit::Train => 0,
            DataSplit::Validation => 1,
        }
    }

    /// Inverse of [`DataSplit::code`].
    pub fn from_code(c: u8) -> Option<DataSplit> {
        match c {
            0 => Some(DataSplit::Train),
            1 => Some(DataSplit::Validation),
            _ => None,
        }
    }

    /// `"train"` or `"validation"`.
    pub fn name(self) -> &'static str {
        match self {
            DataSplit::Train => "train",
            DataSplit::Validation => "validation",
        }
    }
}

/// The `condition` tensor's code: 0 none, 1 colour, 2 size, 3 shape.
pub fn condition_code(c: Option<Condition>) -> u8 {
    match c {
        None => 0,
        Some(Condition::Color) => 1,
        Some(Condition::Size) => 2,
        Some(Condition::Shape) => 3,
    }
}

/// Inverse of [`condition_code`]; `None` for codes above 3.
pub fn condition_from_code(c: u8) -> Option<Option<Condition>> {
    match c {
        0 => Some(None),
        1 => Some(Some(Condition::Color)),
        2 => Some(Some(Condition::Size)),
        3 => Some(Some(Condition::Shape)),
        _ => None,
    }
}

/// A named dataset recipe. The image size is the one field [`DataPreset::image_size`];
/// everything else of the camera is [`CameraConfig::default`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DataPreset {
    /// `tiny`, `quick`, `paper`, or the name a caller gives a custom recipe.
    pub name: String,
    /// Training episodes (indices `0..train_episodes`).
    pub train_episodes: usize,
    /// Validation episodes (the indices after the training ones).
    pub validation_episodes: usize,
    /// Image height = width, pixels.
    pub image_size: u32,
    /// Episodes per shard file (the last shard may hold fewer).
    pub shard_episodes: usize,
    /// Fewest bowls per scene.
    pub min_bowls: usize,
    /// Most bowls per scene (at most [`mpn_sim::MAX_BOWLS`]).
    pub max_bowls: usize,
    /// The scripted demonstrator's settings (T = `demo.steps`, `demo.dt`).
    pub demo: DemoConfig,
}

impl DataPreset {
    /// Names accepted by [`DataPreset::by_name`].
    pub const NAMES: [&'static str; 3] = ["tiny", "quick", "paper"];

    /// 56 train + 8 validation episodes, 64 × 64 images, shards of 16: tests and CI.
    pub fn tiny() -> Self {
        DataPreset {
            name: "tiny".into(),
            train_episodes: 56,
            validation_episodes: 8,
            image_size: 64,
            shard_episodes: 16,
            min_bowls: 3,
            max_bowls: 5,
            demo: DemoConfig::default(),
        }
    }

    /// 2,000 train + 200 validation episodes, 96 × 96 images: quick experiments.
    pub fn quick() -> Self {
        DataPreset {
            name: "quick".into(),
            train_episodes: 2_000,
            validation_episodes: 200,
            image_size: 96,
            shard_episodes: 1_000,
            ..DataPreset::tiny()
        }
    }

    /// 20,000 train + 2,000 validation episodes, 96 × 96 images: the paper's data size.
    pub fn paper() -> Self {
        DataPreset {
            name: "paper".into(),
            train_episodes: 20_000,
            validation_episodes: 2_000,
            ..DataPreset::quick()
        }
    }

    /// The preset called `name` (one of [`DataPreset::NAMES`]).
    pub fn by_name(name: &str) -> Result<Self> {
        match name {
            "tiny" => Ok(Self::tiny()),
            "quick" => Ok(Self::quick()),
            "paper" => Ok(Self::paper()),
            _ => Err(TrainError::InvalidArgument {
                what: "preset",
                message: format!(
                    "unknown preset `{name}`; expected one of {}",
                    Self::NAMES.join(", ")
                ),
            }),
        }
    }

    /// Train + validation episodes (saturating: counts read from a file may be anything,
    /// and [`DatasetConfig::validate`] rejects a sum this large).
    pub fn episodes(&self) -> usize {
        self.train_episodes.saturating_add(self.validation_episodes)
    }

    /// The same recipe with `total` episodes, `validation` of them for validation
    /// (default: the preset's validation fraction of `total`, rounded).
    pub fn with_episodes(mut self, total: usize, validation: Option<usize>) -> Result<Self> {
        let validation = validation.unwrap_or_else(|| {
            let all = self.episodes().max(1);
            (total * self.validation_episodes + all / 2) / all
        });
        if validation > total {
            return Err(TrainError::InvalidArgument {
                what: "validation",
                message: format!("{validation} validation episodes but only {total} in total"),
            });
        }
        self.train_episodes = total - validation;
        self.validation_episodes = validation;
        Ok(self)
    }

    /// The camera: [`CameraConfig::default`] with width = height = `image_size`.
    pub fn camera(&self) -> CameraConfig {
        CameraConfig {
            width: self.image_size,
            height: self.image_size,
            ..CameraConfig::default()
        }
    }

    /// The full generation config for `seed`.
    pub fn config(&self, seed: u64) -> DatasetConfig {
        DatasetConfig {
            preset: self.name.clone(),
            seed,
            generator_version: GENERATOR_VERSION,
            instruct_version: crate::instruct::INSTRUCT_VERSION,
            train_episodes: self.train_episodes,
            validation_episodes: self.validation_episodes,
            shard_episodes: self.shard_episodes,
            bowls: [self.min_bowls, self.max_bowls],
            camera: self.camera(),
            demo: self.demo.clone(),
        }
    }
}

/// Everything that determines a dataset's content. Stored in the manifest and in every
/// shard record; two directories with equal configs hold byte-identical data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetConfig {
    /// Preset name.
    pub preset: String,
    /// Dataset seed.
    pub seed: u64,
    /// [`GENERATOR_VERSION`] at generation time.
    pub generator_version: u32,
    /// [`crate::instruct::INSTRUCT_VERSION`] at generation time.
    pub instruct_version: u32,
    /// Training episodes.
    pub train_episodes: usize,
    /// Validation episodes.
    pub validation_episodes: usize,
    /// Episodes per shard.
    pub shard_episodes: usize,
    /// Inclusive range of the bowl count per scene.
    pub bowls: [usize; 2],
    /// The camera (image size = `camera.width` × `camera.height`).
    pub camera: CameraConfig,
    /// The demonstrator.
    pub demo: DemoConfig,
}

impl DatasetConfig {
    /// Train + validation episodes (saturating: counts read from a file may be anything,
    /// and [`DatasetConfig::validate`] rejects a sum this large).
    pub fn episodes(&self) -> usize {
        self.train_episodes.saturating_add(self.validation_episodes)
    }

    /// Number of shards.
    pub fn shard_count(&self) -> usize {
        self.episodes().div_ceil(self.shard_episodes.max(1))
    }

    /// Episode index range of shard `k`.
    pub fn shard_range(&self, k: usize) -> std::ops::Range<usize> {
        let lo = (k * self.shard_episodes).min(self.episodes());
        lo..((k + 1) * self.shard_episodes).min(self.episodes())
    }

    /// Split of episode `i`.
    pub fn split_of(&self, i: usize) -> DataSplit {
        if i < self.train_episodes {
            DataSplit::Train
        } else {
            DataSplit::Validation
        }
    }

    /// The scene spec episodes with `condition` are sampled from.
    pub fn scene_spec(&self, condition: Option<Condition>) -> SceneSpec {
        SceneSpec {
            bowls: self.bowls[0]..=self.bowls[1],
            condition,
        }
    }

    /// sha256 (hex) of the config's JSON form: the dataset's identity.
    pub fn id(&self) -> String {
        // Serializing plain structs of numbers and strings cannot fail.
        let json = serde_json::to_vec(self).unwrap_or_default();
        sha256_hex(&json)
    }

    /// Checks the values generation relies on.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &'static str, message: String| {
            Err(TrainError::InvalidArgument { what, message })
        };
        if self.episodes() == 0 {
            return bad("episodes", "a dataset needs at least one episode".into());
        }
        if self.episodes() as u64 >= 1 << INDEX_BITS {
            return bad(
                "episodes",
                format!("{} exceeds 2^{INDEX_BITS}", self.episodes()),
            );
        }
        if self.shard_episodes == 0 {
            return bad("shard_episodes", "must be at least 1".into());
        }
        let [lo, hi] = self.bowls;
        if lo < 2 || lo > hi || hi > mpn_sim::MAX_BOWLS {
            return bad(
                "bowls",
                format!(
                    "{lo}..={hi} must lie within 2..={} (conditioned scenes need two bowls)",
                    mpn_sim::MAX_BOWLS
                ),
            );
        }
        if self.camera.width == 0 || self.camera.height == 0 {
            return bad("image_size", "must be at least 1 pixel".into());
        }
        Ok(())
    }
}

/// sha256 of `bytes` as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    let mut s = String::with_capacity(64);
    for b in digest {
        s.push_str(&format!("{b:02x}"));
    }
    s
}

// ---- Seeds ---------------------------------------------------------------------------
//
// A scene seed is `mix(key(seed) ^ word)` where `mix` is the splitmix64 finalizer (a
// bijection of u64) and `word` packs a domain byte in bits 56..64 with an index below it.
// Training words use domain 0x01 (attempt in bits 40..56, episode index in bits 0..40);
// evaluation words use domain 0x80 | tag (index in bits 0..56). For one dataset seed the
// words of different domains differ, XOR with the same key keeps them different and `mix`
// is injective, so an evaluation seed can never equal a training scene seed.

const DOMAIN_TRAIN: u64 = 0x01;
const DOMAIN_EVAL: u64 = 0x80;
const INDEX_BITS: u32 = 40;

/// The splitmix64 output function (a bijection of `u64`).
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn key(seed: u64) -> u64 {
    // "mpn-data" in ASCII, so seed 0 does not give key 0.
    mix(seed ^ 0x6d70_6e2d_6461_7461).wrapping_add(0x9e37_79b9_7f4a_7c15)
}

/// The scene seed of training/validation episode `index` of the dataset with `seed`
/// (the seed passed to [`mpn_sim::sample_scene`] when its first demonstration succeeds).
/// Same as [`scene_seed`]`(seed, index, 0)`.
pub fn episode_seed(seed: u64, index: u64) -> u64 {
    scene_seed(seed, index, 0)
}

/// The scene seed of attempt `attempt` of episode `index`: episodes whose demonstration
/// fails are resampled with attempts 1, 2, … . `index` is taken modulo 2^40 and `attempt`
/// modulo 2^16.
pub fn scene_seed(seed: u64, index: u64, attempt: u32) -> u64 {
    let word = (DOMAIN_TRAIN << 56)
        | ((attempt as u64 & 0xffff) << INDEX_BITS)
        | (index & ((1 << INDEX_BITS) - 1));
    mix(key(seed) ^ word)
}

/// The scene seed of evaluation scene `index` in the evaluation domain `tag` (use
/// [`condition_code`] for the four conditions; any tag below 128 is a separate domain,
/// e.g. 4 for six-bowl scenes, 5 for invalid-target scenes). For the same `seed` it never
/// equals any [`scene_seed`] of a training or validation episode (any index, any
/// attempt), nor an evaluation seed of another tag or index. `tag` is taken modulo 128
/// and `index` modulo 2^56.
pub fn eval_seed(seed: u64, tag: u8, index: u64) -> u64 {
    let word = ((DOMAIN_EVAL | (tag as u64 & 0x7f)) << 56) | (index & ((1 << 56) - 1));
    mix(key(seed) ^ word)
}

/// The seed of the per-episode ChaCha8 streams (condition, sentences).
fn stream_seed(seed: u64, index: u64) -> u64 {
    mix(episode_seed(seed, index) ^ 0x5e17_e2ce_0000_0000)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mix_is_a_bijection_on_a_sample() {
        let mut v: Vec<u64> = (0..100_000u64).map(mix).collect();
        v.sort_unstable();
        v.dedup();
        assert_eq!(v.len(), 100_000);
    }

    #[test]
    fn presets_by_name() {
        for n in DataPreset::NAMES {
            assert_eq!(DataPreset::by_name(n).unwrap().name, n);
        }
        assert!(DataPreset::by_name("huge").is_err());
        assert_eq!(DataPreset::tiny().episodes(), 64);
        assert_eq!(DataPreset::paper().episodes(), 22_000);
        let p = DataPreset::quick().with_episodes(110, None).unwrap();
        assert_eq!((p.train_episodes, p.validation_episodes), (100, 10));
    }
}
