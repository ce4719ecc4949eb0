//! The reader: validates a dataset directory and loads it into memory.

use std::path::{Path, PathBuf};

use mpn_sim::{sample_scene, BowlKind, Color, Condition, Scene, Shape, Size};
use safetensors::SafeTensors;

use super::format::{build_manifest, parse_strict, parse_value_strict, tensor_specs};
use super::generate::shard_names;
use super::{
    condition_from_code, sha256_hex, DataSplit, DatasetConfig, Manifest, SentenceRecord,
    SplitCountsPair, BOWL_COLS, BOWL_ROWS, FORMAT, FORMAT_VERSION,
};
use crate::instruct::Features;
use crate::{Result, TrainError};

/// Episodes as flat row-major arrays (what the training loader turns into tensors).
/// Row `i` of every field is episode `episodes[i]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeBatch {
    /// Episodes.
    pub n: usize,
    /// Image height.
    pub h: usize,
    /// Image width.
    pub w: usize,
    /// Trajectory samples per episode.
    pub t: usize,
    /// Sample period of `joints`, seconds.
    pub dt: f64,
    /// `n × h × w × 3` RGB bytes.
    pub images: Vec<u8>,
    /// `n × t × 7`: six joint angles (radians) and the gripper (1 closed … 0 open).
    pub joints: Vec<f32>,
    /// `n × 6`: the arm's start configuration (= `joints[i][0][..6]`).
    pub start_joints: Vec<f32>,
    /// `n × 3`: x, y (metres, base frame) and yaw (radians) of the target bowl.
    pub target: Vec<f32>,
    /// `n × 3`: size, shape and colour index of the target bowl.
    pub target_kind: Vec<u8>,
    /// `n`: index of the target among the episode's bowls.
    pub target_index: Vec<u8>,
    /// `n × 6 × 6`: x, y, yaw, size, shape, colour per bowl; rows past `bowl_count` are
    /// `0, 0, 0, -1, -1, -1`.
    pub bowls: Vec<f32>,
    /// `n`: bowls in the scene.
    pub bowl_count: Vec<u8>,
    /// `n`: 0 none, 1 colour, 2 size, 3 shape.
    pub conditions: Vec<u8>,
    /// `n`: 0 train, 1 validation.
    pub splits: Vec<u8>,
    /// `n`: global episode indices.
    pub episodes: Vec<u64>,
    /// `n`: the seed the scene was sampled from ([`mpn_sim::sample_scene`]).
    pub scene_seeds: Vec<u64>,
    /// `n`: failed scene samples before the episode's scene.
    pub resampled: Vec<u8>,
    /// `n` commands (train vocabulary).
    pub sentences: Vec<String>,
    /// `n`: the features each command names.
    pub features: Vec<Features>,
    /// `n`: template index of each command.
    pub templates: Vec<usize>,
    /// `n`: held-out-vocabulary commands (validation episodes only).
    pub held_out_sentences: Vec<Option<String>>,
}

impl EpisodeBatch {
    /// Image of row `i`, `h × w × 3` bytes.
    pub fn image(&self, i: usize) -> &[u8] {
        let s = self.h * self.w * 3;
        &self.images[i * s..(i + 1) * s]
    }

    /// Trajectory of row `i`, `t × 7` values.
    pub fn trajectory(&self, i: usize) -> &[f32] {
        let s = self.t * 7;
        &self.joints[i * s..(i + 1) * s]
    }

    /// Condition of row `i`.
    pub fn condition(&self, i: usize) -> Option<Condition> {
        condition_from_code(self.conditions[i]).flatten()
    }

    /// Bowl kinds of row `i`, in scene order.
    pub fn kinds(&self, i: usize) -> Vec<BowlKind> {
        (0..self.bowl_count[i] as usize)
            .map(|r| {
                let row = &self.bowls[(i * BOWL_ROWS + r) * BOWL_COLS..][..BOWL_COLS];
                BowlKind::new(
                    Size::ALL[row[3] as usize],
                    Shape::ALL[row[4] as usize],
                    Color::ALL[row[5] as usize],
                )
            })
            .collect()
    }

    /// The exact scene of row `i`, resampled from its seed with `cfg`'s scene spec.
    pub fn scene(&self, i: usize, cfg: &DatasetConfig) -> Result<Scene> {
        Ok(sample_scene(
            self.scene_seeds[i],
            &cfg.scene_spec(self.condition(i)),
        )?)
    }

    /// The rows `rows` (in that order) as a new batch.
    pub fn select(&self, rows: &[usize]) -> EpisodeBatch {
        fn pick<T: Clone>(v: &[T], rows: &[usize], width: usize) -> Vec<T> {
            let mut out = Vec::with_capacity(rows.len() * width);
            for &r in rows {
                out.extend_from_slice(&v[r * width..(r + 1) * width]);
            }
            out
        }
        EpisodeBatch {
            n: rows.len(),
            h: self.h,
            w: self.w,
            t: self.t,
            dt: self.dt,
            images: pick(&self.images, rows, self.h * self.w * 3),
            joints: pick(&self.joints, rows, self.t * 7),
            start_joints: pick(&self.start_joints, rows, 6),
            target: pick(&self.target, rows, 3),
            target_kind: pick(&self.target_kind, rows, 3),
            target_index: pick(&self.target_index, rows, 1),
            bowls: pick(&self.bowls, rows, BOWL_ROWS * BOWL_COLS),
            bowl_count: pick(&self.bowl_count, rows, 1),
            conditions: pick(&self.conditions, rows, 1),
            splits: pick(&self.splits, rows, 1),
            episodes: pick(&self.episodes, rows, 1),
            scene_seeds: pick(&self.scene_seeds, rows, 1),
            resampled: pick(&self.resampled, rows, 1),
            sentences: pick(&self.sentences, rows, 1),
            features: pick(&self.features, rows, 1),
            templates: pick(&self.templates, rows, 1),
            held_out_sentences: pick(&self.held_out_sentences, rows, 1),
        }
    }
}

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
    /// against the manifest, and loads everything. Every failure is a [`TrainError`]
    /// naming the offending file.
    pub fn open(dir: impl AsRef<Path>) -> Result<Dataset> {
        let dir = dir.as_ref().to_path_buf();
        let mpath = dir.join("manifest.json");
        let bytes = std::fs::read(&mpath).map_err(|e| TrainError::io(&mpath, e))?;
        let raw: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| TrainError::format(&mpath, "-", format!("not valid JSON: {e}")))?;
        // Check the format tag first, so a file of another kind or version gets a clear
        // message rather than a missing-field one.
        match raw.get("format").and_then(|v| v.as_str()) {
            Some(FORMAT) => {}
            other => {
                return Err(TrainError::format(
                    &mpath,
                    "format",
                    format!("expected \"{FORMAT}\", found {other:?}"),
                ))
            }
        }
        match raw.get("format_version").and_then(|v| v.as_u64()) {
            Some(v) if v == FORMAT_VERSION as u64 => {}
            other => {
                return Err(TrainError::format(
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
            let data = std::fs::read(&path).map_err(|e| TrainError::io(&path, e))?;
            if data.len() as u64 != s.bytes {
                return Err(TrainError::corrupt(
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
                return Err(TrainError::corrupt(
                    &path,
                    format!("sha256 {sha} does not match the manifest's {}", s.sha256),
                ));
            }
            let before = all.n;
            read_shard(&path, &data, cfg, s.first_episode, s.episodes, &mut all)?;
            let spath = dir.join(&s.sentences);
            let text = std::fs::read(&spath).map_err(|e| TrainError::io(&spath, e))?;
            let sha = sha256_hex(&text);
            if sha != s.sentences_sha256 {
                return Err(TrainError::corrupt(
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
                return Err(TrainError::corrupt(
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
            return Err(TrainError::format(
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
    let bad = |field: &str, message: String| Err(TrainError::format(path, field, message));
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

fn read_shard(
    path: &Path,
    data: &[u8],
    cfg: &DatasetConfig,
    first: usize,
    n: usize,
    out: &mut EpisodeBatch,
) -> Result<()> {
    let st = SafeTensors::deserialize(data)
        .map_err(|e| TrainError::corrupt(path, format!("not a valid safetensors file: {e}")))?;
    let specs = tensor_specs(cfg);
    let mut names: Vec<&str> = st.names();
    names.sort_unstable();
    let want: Vec<&str> = specs.keys().map(String::as_str).collect();
    if names != want {
        return Err(TrainError::corrupt(
            path,
            format!("holds tensors {names:?}, expected {want:?}"),
        ));
    }
    let get = |name: &str| -> Result<&[u8]> {
        let spec = &specs[name];
        let view = st
            .tensor(name)
            .map_err(|e| TrainError::corrupt(path, format!("tensor `{name}`: {e}")))?;
        let mut shape = vec![n];
        shape.extend_from_slice(&spec.shape);
        let dtype = view.dtype().to_string();
        if dtype != spec.dtype || view.shape() != shape.as_slice() {
            return Err(TrainError::corrupt(
                path,
                format!(
                    "tensor `{name}` is {dtype} {:?}, expected {} {shape:?}",
                    view.shape(),
                    spec.dtype
                ),
            ));
        }
        Ok(view.data())
    };
    let f32s = |b: &[u8]| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let u64s = |b: &[u8]| -> Vec<u64> {
        b.chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect()
    };
    let episodes: Vec<u64> = u64s(get("episode")?);
    let splits = get("split")?.to_vec();
    let conditions = get("condition")?.to_vec();
    let bowl_count = get("bowl_count")?.to_vec();
    let target_index = get("target_index")?.to_vec();
    let target_kind = get("target_kind")?.to_vec();
    let bowls = f32s(get("bowls")?);
    for j in 0..n {
        let i = first + j;
        let bad = |what: String| {
            Err(TrainError::corrupt(
                path,
                format!("episode row {j}: {what}"),
            ))
        };
        if episodes[j] != i as u64 {
            return bad(format!(
                "`episode` is {} but the manifest places episode {i} here",
                episodes[j] as i64
            ));
        }
        if splits[j] != cfg.split_of(i).code() {
            return bad(format!(
                "`split` is {} but episode {i} is {}",
                splits[j],
                cfg.split_of(i).name()
            ));
        }
        if conditions[j] > 3 {
            return bad(format!("`condition` code {} is not 0..=3", conditions[j]));
        }
        let count = bowl_count[j] as usize;
        if count < cfg.bowls[0] || count > cfg.bowls[1] {
            return bad(format!("`bowl_count` {count} outside {:?}", cfg.bowls));
        }
        if target_index[j] as usize >= count {
            return bad(format!(
                "`target_index` {} but {count} bowls",
                target_index[j]
            ));
        }
        let kind_ok =
            target_kind[j * 3] < 2 && target_kind[j * 3 + 1] < 2 && target_kind[j * 3 + 2] < 5;
        if !kind_ok {
            return bad(format!(
                "`target_kind` {:?} out of range",
                &target_kind[j * 3..j * 3 + 3]
            ));
        }
        for r in 0..count {
            let row = &bowls[(j * BOWL_ROWS + r) * BOWL_COLS..][..BOWL_COLS];
            let ok = [(row[3], 2.0), (row[4], 2.0), (row[5], 5.0)]
                .iter()
                .all(|(v, hi)| *v >= 0.0 && v < hi && v.fract() == 0.0);
            if !ok {
                return bad(format!("`bowls` row {r} has kind {:?}", &row[3..]));
            }
        }
    }
    out.n += n;
    out.images.extend_from_slice(get("images")?);
    out.joints.extend(f32s(get("joints")?));
    out.start_joints.extend(f32s(get("start_joints")?));
    out.target.extend(f32s(get("target")?));
    out.target_kind.extend(target_kind);
    out.target_index.extend(target_index);
    out.bowls.extend(bowls);
    out.bowl_count.extend(bowl_count);
    out.conditions.extend(conditions);
    out.splits.extend(splits);
    out.episodes.extend(episodes);
    out.scene_seeds.extend(u64s(get("scene_seed")?));
    out.resampled.extend_from_slice(get("resampled")?);
    Ok(())
}

fn read_sentences(
    path: &Path,
    text: &[u8],
    first: usize,
    n: usize,
    out: &mut EpisodeBatch,
) -> Result<()> {
    let text = std::str::from_utf8(text)
        .map_err(|e| TrainError::corrupt(path, format!("not UTF-8: {e}")))?;
    let lines: Vec<&str> = text.lines().collect();
    if lines.len() != n {
        return Err(TrainError::corrupt(
            path,
            format!("{} lines, expected {n} (one per episode)", lines.len()),
        ));
    }
    for (j, line) in lines.iter().enumerate() {
        let at = path.with_file_name(format!(
            "{}:{}",
            path.file_name()
                .and_then(|f| f.to_str())
                .unwrap_or("sentences"),
            j + 1
        ));
        let rec: SentenceRecord = parse_strict(&at, line.as_bytes())?;
        let i = first + j;
        if rec.episode != i {
            return Err(TrainError::format(
                &at,
                "episode",
                format!("{} but expected {i}", rec.episode),
            ));
        }
        let validation = out.splits[i] == DataSplit::Validation.code();
        if validation != rec.held_out_sentence.is_some() {
            return Err(TrainError::format(
                &at,
                "held_out_sentence",
                "present exactly for validation episodes",
            ));
        }
        out.sentences.push(rec.sentence);
        out.features.push(rec.features);
        out.templates.push(rec.template);
        out.held_out_sentences.push(rec.held_out_sentence);
    }
    Ok(())
}
