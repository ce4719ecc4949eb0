//! Dataset recipes: named presets ([`DataPreset`]), the full generation config
//! ([`DatasetConfig`], the dataset's identity), splits and condition codes.

use mpn_sim::{CameraConfig, Condition, DemoConfig, SceneSpec};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::seeds::INDEX_BITS;
use crate::{DataError, Result};

/// Version of the episode generator (seeding, resampling, condition sampling). Bump it
/// whenever the same config would produce different data.
pub const GENERATOR_VERSION: u32 = 1;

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
    /// The scripted demonstrator's settings (T = `demo.steps`, `demo.dt`). Every preset
    /// records [`DemoConfig::hold`] (the arm stays where it lets go, so the DMP goal a policy
    /// predicts is the release pose); `gen-data --demonstrator retreat` gives the first
    /// datasets' demonstrator.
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
            demo: DemoConfig::hold(),
        }
    }

    /// 20,000 train + 1,000 validation episodes, 96 × 96 images: a first model in minutes.
    /// Demonstrations are cheap and a network trained on a tenth of them overfits, so the
    /// quick recipe spends its time on few epochs over the paper's amount of data.
    pub fn quick() -> Self {
        DataPreset {
            name: "quick".into(),
            train_episodes: 20_000,
            validation_episodes: 1_000,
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
            _ => Err(DataError::InvalidArgument {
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
            return Err(DataError::InvalidArgument {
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
        let bad =
            |what: &'static str, message: String| Err(DataError::InvalidArgument { what, message });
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_by_name() {
        for n in DataPreset::NAMES {
            assert_eq!(DataPreset::by_name(n).unwrap().name, n);
        }
        assert!(DataPreset::by_name("huge").is_err());
        assert_eq!(DataPreset::tiny().episodes(), 64);
        assert_eq!(DataPreset::paper().episodes(), 22_000);
        let p = DataPreset::quick().with_episodes(110, None).unwrap();
        assert_eq!((p.train_episodes, p.validation_episodes), (105, 5));
    }
}
