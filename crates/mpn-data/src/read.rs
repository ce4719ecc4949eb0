//! The reader: validates a dataset directory and loads it into memory.

use std::path::{Path, PathBuf};

use crate::batch::EpisodeBatch;
use crate::manifest::{build_manifest, parse_value_strict, Manifest, SplitCountsPair};
use crate::schema::{tensor_specs, FORMAT, FORMAT_VERSION};
use crate::shard::{read_sentences, read_shard, shard_names};
use crate::{sha256_hex, DataError, DataSplit, DatasetConfig, Result};

/// A dataset read into memory and validated.
#[derive(Clone, Debug)]
pub struct Dataset {
    dir: PathBuf,
    manifest: Manifest,
    all: EpisodeBatch,
}

impl Dataset {
    /// Opens the dataset in `dir`: parses `manifest.json` strictly (unknown or missing
    /// fields, wrong format or version are errors naming the field), checks the sha256
    /// and size of every shard and sentences file, parses the shards and checks every
    /// tensor's name, dtype and shape, the episode indices, splits, codes and the counts
    /// against the manifest, and loads everything. Every failure is a [`DataError`]
    /// naming the offending file.
    pub fn open(dir: impl AsRef<Path>) -> Result<Dataset> {
        let dir = dir.as_ref().to_path_buf();
        let mpath = dir.join("manifest.json");
        let bytes = std::fs::read(&mpath).map_err(|e| DataError::io(&mpath, e))?;
        let raw: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| DataError::format(&mpath, "-", format!("not valid JSON: {e}")))?;
        // Check the format tag first, so a file of another kind or version gets a clear
        // message rather than a missing-field one.
        match raw.get("format").and_then(|v| v.as_str()) {
            Some(FORMAT) => {}
            other => {
                return Err(DataError::format(
                    &mpath,
                    "format",
                    format!("expected \"{FORMAT}\", found {other:?}"),
                ))
            }
        }
        match raw.get("format_version").and_then(|v| v.as_u64()) {
            Some(v) if v == FORMAT_VERSION as u64 => {}
            other => {
                return Err(DataError::format(
                    &mpath,
                    "format_version",
                    format!("this reader supports version {FORMAT_VERSION}, found {other:?}"),
                ))
            }
        }
        let manifest: Manifest = parse_value_strict(&mpath, raw)?;
        check_manifest(&mpath, &manifest)?;
        let cfg = &manifest.config;
        let (h, w, t) = (
            cfg.camera.height as usize,
            cfg.camera.width as usize,
            cfg.demo.steps,
        );
        let mut all = EpisodeBatch {
            h,
            w,
            t,
            dt: cfg.demo.dt,
            ..EpisodeBatch::default()
        };
        let mut counts = SplitCountsPair::default();
        for s in &manifest.shards {
            let path = dir.join(&s.file);
            let data = std::fs::read(&path).map_err(|e| DataError::io(&path, e))?;
            if data.len() as u64 != s.bytes {
                return Err(DataError::corrupt(
                    &path,
                    format!(
                        "{} bytes, but the manifest says {} (truncated or replaced?)",
                        data.len(),
                        s.bytes
                    ),
                ));
            }
            let sha = sha256_hex(&data);
            if sha != s.sha256 {
                return Err(DataError::corrupt(
                    &path,
                    format!("sha256 {sha} does not match the manifest's {}", s.sha256),
                ));
            }
            let before = all.n;
            read_shard(&path, &data, cfg, s.first_episode, s.episodes, &mut all)?;
            let spath = dir.join(&s.sentences);
            let text = std::fs::read(&spath).map_err(|e| DataError::io(&spath, e))?;
            let sha = sha256_hex(&text);
            if sha != s.sentences_sha256 {
                return Err(DataError::corrupt(
                    &spath,
                    format!(
                        "sha256 {sha} does not match the manifest's {}",
                        s.sentences_sha256
                    ),
                ));
            }
            read_sentences(&spath, &text, s.first_episode, s.episodes, &mut all)?;
            let mut shard_counts = SplitCountsPair::default();
            for i in before..all.n {
                let split = DataSplit::from_code(all.splits[i]).unwrap_or(DataSplit::Train);
                shard_counts.add(split, all.conditions[i]);
            }
            if shard_counts != s.counts {
                return Err(DataError::corrupt(
                    &path,
                    format!(
                        "episode counts {shard_counts:?} differ from the manifest's {:?}",
                        s.counts
                    ),
                ));
            }
            counts.merge(&shard_counts);
        }
        if counts != manifest.counts {
            return Err(DataError::format(
                &mpath,
                "counts",
                format!("the shards hold {counts:?}"),
            ));
        }
        Ok(Dataset { dir, manifest, all })
    }

    /// The dataset directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The generation config.
    pub fn config(&self) -> &DatasetConfig {
        &self.manifest.config
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.all.n
    }

    /// Whether the dataset has no episodes.
    pub fn is_empty(&self) -> bool {
        self.all.n == 0
    }

    /// Every episode, in index order.
    pub fn all(&self) -> &EpisodeBatch {
        &self.all
    }

    /// The episodes of `split`, in index order (a copy).
    pub fn split(&self, split: DataSplit) -> EpisodeBatch {
        let rows: Vec<usize> = (0..self.all.n)
            .filter(|&i| self.all.splits[i] == split.code())
            .collect();
        self.all.select(&rows)
    }
}

/// Consistency of the manifest with itself (before touching any shard).
fn check_manifest(path: &Path, m: &Manifest) -> Result<()> {
    let bad = |field: &str, message: String| Err(DataError::format(path, field, message));
    let cfg = &m.config;
    if m.config_sha256 != cfg.id() {
        return bad(
            "config_sha256",
            format!(
                "{} does not match the config ({})",
                m.config_sha256,
                cfg.id()
            ),
        );
    }
    if let Err(e) = cfg.validate() {
        return bad("config", e.to_string());
    }
    // Everything derived from the config must be what the writer derives.
    let expect = build_manifest(cfg, m.shards.clone());
    if m.episodes != expect.episodes {
        return bad(
            "episodes",
            format!("{} but the config has {}", m.episodes, expect.episodes),
        );
    }
    if m.image != expect.image {
        return bad(
            "image",
            format!("{:?} but the camera gives {:?}", m.image, expect.image),
        );
    }
    if m.steps != expect.steps || m.dt != expect.dt {
        return bad(
            "steps",
            format!(
                "steps {} dt {} but the demo config has steps {} dt {}",
                m.steps, m.dt, expect.steps, expect.dt
            ),
        );
    }
    if m.dof_names != expect.dof_names {
        return bad("dof_names", format!("expected {:?}", expect.dof_names));
    }
    if m.sentences != expect.sentences {
        return bad("sentences", format!("expected {:?}", expect.sentences));
    }
    if m.tensors != tensor_specs(cfg) {
        return bad(
            "tensors",
            "tensor list differs from this format version's".into(),
        );
    }
    if m.resampled != expect.resampled {
        return bad(
            "resampled",
            format!("{} but the shards sum to {}", m.resampled, expect.resampled),
        );
    }
    if m.shards.len() != cfg.shard_count() {
        return bad(
            "shards",
            format!(
                "{} shards but the config needs {}",
                m.shards.len(),
                cfg.shard_count()
            ),
        );
    }
    for (k, s) in m.shards.iter().enumerate() {
        let (file, sentences, _) = shard_names(k);
        let range = cfg.shard_range(k);
        if s.file != file || s.sentences != sentences {
            return bad(
                &format!("shards[{k}].file"),
                format!("expected `{file}` and `{sentences}`"),
            );
        }
        if s.first_episode != range.start || s.episodes != range.len() {
            return bad(
                &format!("shards[{k}].episodes"),
                format!("expected episodes {}..{}", range.start, range.end),
            );
        }
    }
    if m.counts.train.total != cfg.train_episodes
        || m.counts.validation.total != cfg.validation_episodes
    {
        return bad(
            "counts",
            format!(
                "totals {}/{} differ from the config's {}/{}",
                m.counts.train.total,
                m.counts.validation.total,
                cfg.train_episodes,
                cfg.validation_episodes
            ),
        );
    }
    Ok(())
}
