//! The on-disk records: manifest, shard records, sentence lines, and the strict JSON
//! parsing shared by all of them.

use std::collections::BTreeMap;
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::instruct::Features;
use crate::schema::{tensor_specs, TensorSpec, DOF_NAMES, FORMAT, FORMAT_VERSION};
use crate::{DataError, DataSplit, DatasetConfig, Result};

/// `manifest.json`: what a dataset directory holds. Every field is required and unknown
/// fields are rejected (also inside `config.camera` and `config.demo`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`FORMAT`] (`"mpn-dataset"`).
    pub format: String,
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// The software that wrote it (informational). Stays `"mpn-train <version>"`, the
    /// crate that first wrote this format, so a dataset's bytes do not depend on which
    /// crate of the workspace holds the writer.
    pub software: String,
    /// Everything that determines the content (preset, seed, generator versions, episode
    /// counts, camera, demonstrator).
    pub config: DatasetConfig,
    /// sha256 of `config`'s JSON form ([`DatasetConfig::id`]).
    pub config_sha256: String,
    /// Total episodes (= train + validation).
    pub episodes: usize,
    /// Episodes per split and condition.
    pub counts: SplitCountsPair,
    /// Episodes whose first scene sample had to be resampled (failed demonstration),
    /// summed over all resamples.
    pub resampled: usize,
    /// Image layout of `images`.
    pub image: ImageInfo,
    /// Samples per trajectory T (= `config.demo.steps`).
    pub steps: usize,
    /// Sample period of `joints`, seconds (= `config.demo.dt`).
    pub dt: f64,
    /// Names of the 7 channels of `joints` ([`DOF_NAMES`]).
    pub dof_names: Vec<String>,
    /// Where the sentences are: `"per-shard jsonl"` (each shard's `sentences` file).
    pub sentences: String,
    /// Tensor name → dtype and per-episode shape (every shard holds exactly these, with a
    /// leading episode dimension).
    pub tensors: BTreeMap<String, TensorSpec>,
    /// The shards, in episode order.
    pub shards: Vec<ShardEntry>,
}

/// Image layout.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageInfo {
    /// Height H, pixels.
    pub height: u32,
    /// Width W, pixels.
    pub width: u32,
    /// Channels (3, RGB).
    pub channels: u32,
    /// Memory layout, `"NHWC"` (row-major, top row first).
    pub layout: String,
}

/// Episode counts of one split.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitCounts {
    /// All episodes of the split.
    pub total: usize,
    /// Unconditioned episodes.
    pub none: usize,
    /// Colour-conditioned episodes.
    pub color: usize,
    /// Size-conditioned episodes.
    pub size: usize,
    /// Shape-conditioned episodes.
    pub shape: usize,
}

impl SplitCounts {
    /// Counts one episode with condition code `c` (0..=3).
    pub fn add(&mut self, c: u8) {
        let one = SplitCounts {
            total: 1,
            none: (c == 0).into(),
            color: (c == 1).into(),
            size: (c == 2).into(),
            shape: (c > 2).into(),
        };
        self.merge(&one);
    }

    /// Saturating: a manifest's per-shard counts may hold any `usize`, and a saturated sum
    /// never matches the counts the reader finds in the shards.
    fn merge(&mut self, o: &SplitCounts) {
        self.total = self.total.saturating_add(o.total);
        self.none = self.none.saturating_add(o.none);
        self.color = self.color.saturating_add(o.color);
        self.size = self.size.saturating_add(o.size);
        self.shape = self.shape.saturating_add(o.shape);
    }
}

/// Counts of both splits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitCountsPair {
    /// Training episodes.
    pub train: SplitCounts,
    /// Validation episodes.
    pub validation: SplitCounts,
}

impl SplitCountsPair {
    /// Counts one episode.
    pub fn add(&mut self, split: DataSplit, condition: u8) {
        match split {
            DataSplit::Train => self.train.add(condition),
            DataSplit::Validation => self.validation.add(condition),
        }
    }

    /// Adds `o`'s counts.
    pub fn merge(&mut self, o: &SplitCountsPair) {
        self.train.merge(&o.train);
        self.validation.merge(&o.validation);
    }
}

/// One shard in the manifest.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardEntry {
    /// The safetensors file, `shard-00000.safetensors` (relative to the dataset directory).
    pub file: String,
    /// sha256 of `file`.
    pub sha256: String,
    /// Size of `file`, bytes.
    pub bytes: u64,
    /// The sentences file, `shard-00000.sentences.jsonl`.
    pub sentences: String,
    /// sha256 of `sentences`.
    pub sentences_sha256: String,
    /// Global index of the shard's first episode.
    pub first_episode: usize,
    /// Episodes in the shard.
    pub episodes: usize,
    /// Resamples (failed demonstrations) in the shard.
    pub resampled: usize,
    /// Episodes per split and condition in the shard.
    pub counts: SplitCountsPair,
}

/// `shard-00000.done.json`: written after a shard's two data files, it marks the shard
/// complete. A generation rerun skips a shard whose record matches the config and whose
/// files match the record's checksums; [`crate::merge`] collects shards by their records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardRecord {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// The config of the dataset the shard belongs to.
    pub config: DatasetConfig,
    /// Shard index.
    pub index: usize,
    /// The shard's manifest entry.
    pub shard: ShardEntry,
}

/// One line of a shard's sentences file (episodes in order).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SentenceRecord {
    /// Global episode index.
    pub episode: usize,
    /// The command (train vocabulary and templates, for both splits).
    pub sentence: String,
    /// The features it names (`["size", "color"]`, order size, shape, colour).
    pub features: Features,
    /// Template index ([`crate::instruct::TEMPLATES`]).
    pub template: usize,
    /// Validation episodes only: a command for the same target that uses held-out words or
    /// templates ([`crate::instruct::Split::HeldOut`]), for language-generalisation tests.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out_sentence: Option<String>,
}

/// The manifest for `cfg` and its shards (in order).
pub(crate) fn build_manifest(cfg: &DatasetConfig, shards: Vec<ShardEntry>) -> Manifest {
    let mut counts = SplitCountsPair::default();
    let mut resampled = 0;
    for s in &shards {
        counts.merge(&s.counts);
        // Saturating, like the counts: the entries may come from a hostile manifest.
        resampled = s.resampled.saturating_add(resampled);
    }
    Manifest {
        format: FORMAT.to_string(),
        format_version: FORMAT_VERSION,
        software: format!("mpn-train {}", env!("CARGO_PKG_VERSION")),
        config: cfg.clone(),
        config_sha256: cfg.id(),
        episodes: cfg.episodes(),
        counts,
        resampled,
        image: ImageInfo {
            height: cfg.camera.height,
            width: cfg.camera.width,
            channels: 3,
            layout: "NHWC".to_string(),
        },
        steps: cfg.demo.steps,
        dt: cfg.demo.dt,
        dof_names: DOF_NAMES.iter().map(|s| s.to_string()).collect(),
        sentences: "per-shard jsonl".to_string(),
        tensors: tensor_specs(cfg),
        shards,
    }
}

/// Pretty JSON with a trailing newline (what every JSON file of a dataset holds).
pub(crate) fn to_json_bytes<T: Serialize>(v: &T) -> Vec<u8> {
    let mut out = serde_json::to_vec_pretty(v).unwrap_or_default();
    out.push(b'\n');
    out
}

/// Parses `bytes` (the content of `path`) as a `T`, rejecting unknown fields anywhere:
/// after parsing, the value is serialized again and every object key of the input must
/// reappear at the same place. Errors name the file and the dotted field path.
pub(crate) fn parse_strict<T: Serialize + DeserializeOwned>(
    path: &Path,
    bytes: &[u8],
) -> Result<T> {
    let raw: serde_json::Value = serde_json::from_slice(bytes)
        .map_err(|e| DataError::format(path, "-", format!("not valid JSON: {e}")))?;
    parse_value_strict(path, raw)
}

pub(crate) fn parse_value_strict<T: Serialize + DeserializeOwned>(
    path: &Path,
    raw: serde_json::Value,
) -> Result<T> {
    let v: T = serde_json::from_value(raw.clone()).map_err(|e| {
        let msg = e.to_string();
        let field = field_from_serde_message(&msg).unwrap_or_else(|| "-".to_string());
        DataError::format(path, field, msg)
    })?;
    let back = serde_json::to_value(&v)
        .map_err(|e| DataError::format(path, "-", format!("cannot re-encode: {e}")))?;
    if let Some(field) = unknown_field(&raw, &back, String::new()) {
        return Err(DataError::format(path, field, "unknown field"));
    }
    Ok(v)
}

/// `missing field `x``/`unknown field `x``-style serde messages name the field.
fn field_from_serde_message(msg: &str) -> Option<String> {
    let start = msg.find('`')? + 1;
    let len = msg[start..].find('`')?;
    Some(msg[start..start + len].to_string())
}

fn unknown_field(raw: &serde_json::Value, back: &serde_json::Value, at: String) -> Option<String> {
    use serde_json::Value;
    let join = |k: &str| {
        if at.is_empty() {
            k.to_string()
        } else {
            format!("{at}.{k}")
        }
    };
    match (raw, back) {
        (Value::Object(a), Value::Object(b)) => {
            for (k, va) in a {
                match b.get(k) {
                    None => return Some(join(k)),
                    Some(vb) => {
                        if let Some(f) = unknown_field(va, vb, join(k)) {
                            return Some(f);
                        }
                    }
                }
            }
            None
        }
        (Value::Array(a), Value::Array(b)) => a
            .iter()
            .zip(b)
            .enumerate()
            .find_map(|(i, (va, vb))| unknown_field(va, vb, format!("{at}[{i}]"))),
        _ => None,
    }
}
