//! Generation: episodes, shards, resumable and shardable runs, merging.

use std::borrow::Cow;
use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::ProgressBar;
use mpn_sim::{
    demonstrate, render, sample_scene, Condition, Demonstration, Robot, Scene, SimError,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use safetensors::tensor::View;
use safetensors::Dtype;

use super::format::{build_manifest, parse_strict, to_json_bytes};
use super::{
    condition_code, scene_seed, sha256_hex, stream_seed, DataSplit, DatasetConfig, SentenceRecord,
    ShardEntry, ShardRecord, SplitCountsPair, BOWL_COLS, BOWL_ROWS, FORMAT_VERSION, MAX_ATTEMPTS,
};
use crate::instruct::{describe, Instruction, Split};
use crate::{Result, TrainError};

/// ChaCha8 stream of the condition draw.
const STREAM_CONDITION: u64 = 1;
/// ChaCha8 stream of the training-vocabulary sentence.
const STREAM_SENTENCE: u64 = 2;
/// ChaCha8 stream of the held-out sentence (validation episodes).
const STREAM_HELD_OUT: u64 = 3;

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
/// with [`super::scene_seed`]`(cfg.seed, index, k)` for attempts `k = 0, 1, …` until the
/// scripted demonstration succeeds (scene sampling and IK failures move on to the next
/// attempt; at most [`MAX_ATTEMPTS`]); the image is rendered with `cfg.camera`; the
/// command names the target as [`describe`] does.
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
    let mut last_error: Option<SimError> = None;
    for attempt in 0..MAX_ATTEMPTS {
        let seed = scene_seed(cfg.seed, index as u64, attempt);
        let scene = match sample_scene(seed, &spec) {
            Ok(s) => s,
            Err(e @ SimError::SceneSampling { .. }) => {
                last_error = Some(e);
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        let demo = match demonstrate(robot, &scene, &cfg.demo) {
            Ok(d) => d,
            Err(e @ (SimError::IkFailed { .. } | SimError::Discontinuous { .. })) => {
                last_error = Some(e);
                continue;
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
        return Ok(Episode {
            index,
            split,
            condition,
            scene,
            demo,
            image,
            instruction,
            held_out,
            resampled: attempt,
        });
    }
    Err(TrainError::InvalidArgument {
        what: "config",
        message: format!(
            "episode {index}: no demonstrable scene in {MAX_ATTEMPTS} attempts (last error: {})",
            last_error.map(|e| e.to_string()).unwrap_or_default()
        ),
    })
}

/// What [`generate`] should do.
#[derive(Clone, Debug, PartialEq)]
pub struct GenOptions {
    /// The dataset.
    pub config: DatasetConfig,
    /// `Some((i, n))`: only the shards `k` with `k % n == i` (part `i` of `n`).
    pub shard: Option<(usize, usize)>,
    /// Replace a different dataset found in the output directory (only the dataset's own
    /// files are deleted).
    pub force: bool,
}

/// What a [`generate`] or [`merge`] run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GenReport {
    /// Shards of the whole dataset.
    pub shards_total: usize,
    /// Shards this run generated (or copied, for [`merge`]).
    pub generated: Vec<usize>,
    /// Shards of this run's part that were already complete and verified.
    pub skipped: Vec<usize>,
    /// Episodes generated by this run.
    pub episodes_generated: usize,
    /// Resamples among the episodes generated by this run.
    pub resampled: usize,
    /// Shards of the dataset still missing (other parts not generated yet).
    pub missing: Vec<usize>,
    /// Whether `manifest.json` was written (every shard complete).
    pub manifest_written: bool,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// File names of shard `k`: (tensors, sentences, record).
pub(crate) fn shard_names(k: usize) -> (String, String, String) {
    (
        format!("shard-{k:05}.safetensors"),
        format!("shard-{k:05}.sentences.jsonl"),
        format!("shard-{k:05}.done.json"),
    )
}

/// Shard index of a file name of ours, and whether it is a partial (temporary) file.
fn parse_shard_name(name: &str) -> Option<(usize, bool)> {
    let rest = name.strip_prefix("shard-")?;
    let (digits, tail) = rest.split_at(rest.find('.')?);
    if digits.len() != 5 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let k: usize = digits.parse().ok()?;
    // Temporary siblings are `<name>.tmp-<pid>` (crate::atomic::temp_path).
    let (tail, partial) = match tail.find(".tmp-") {
        Some(p) => (&tail[..p], true),
        None => (tail, false),
    };
    matches!(tail, ".safetensors" | ".sentences.jsonl" | ".done.json").then_some((k, partial))
}

fn is_manifest_name(name: &str) -> bool {
    name == "manifest.json" || name.starts_with("manifest.json.tmp-")
}

/// Writes `bytes` to `dir/name` through a temporary sibling that is synced and renamed
/// ([`crate::atomic::write_atomic`]), so `name` is either absent, old or complete.
fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> Result<()> {
    crate::atomic::write_atomic(&dir.join(name), bytes)
}

fn read(path: &Path) -> Result<Vec<u8>> {
    fs::read(path).map_err(|e| TrainError::io(path, e))
}

/// The entry of shard `k` in `dir` if its record matches `cfg` and both files match the
/// record's checksums; `None` otherwise (absent, stale, damaged).
fn verified_shard(dir: &Path, cfg: &DatasetConfig, k: usize) -> Option<ShardEntry> {
    let (file, sentences, record) = shard_names(k);
    let bytes = fs::read(dir.join(&record)).ok()?;
    let rec: ShardRecord = parse_strict(&dir.join(&record), &bytes).ok()?;
    let range = cfg.shard_range(k);
    let e = &rec.shard;
    let ok = rec.format_version == FORMAT_VERSION
        && rec.config == *cfg
        && rec.index == k
        && e.file == file
        && e.sentences == sentences
        && e.first_episode == range.start
        && e.episodes == range.len();
    if !ok {
        return None;
    }
    let data = fs::read(dir.join(&file)).ok()?;
    if data.len() as u64 != e.bytes || sha256_hex(&data) != e.sha256 {
        return None;
    }
    let text = fs::read(dir.join(&sentences)).ok()?;
    (sha256_hex(&text) == e.sentences_sha256).then(|| e.clone())
}

fn describe_config(c: &DatasetConfig) -> String {
    format!(
        "preset `{}` seed {} ({} + {} episodes, {}x{} images, generator {}/{})",
        c.preset,
        c.seed,
        c.train_episodes,
        c.validation_episodes,
        c.camera.width,
        c.camera.height,
        c.generator_version,
        c.instruct_version
    )
}

/// Makes `dir` ready for dataset `cfg`: creates it, refuses (or with `force` deletes) the
/// files of a different dataset, and removes our stale temporary files of the shards in
/// `mine`.
fn prepare_dir(dir: &Path, cfg: &DatasetConfig, force: bool, mine: &[usize]) -> Result<()> {
    fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    let entries: Vec<String> = fs::read_dir(dir)
        .map_err(|e| TrainError::io(dir, e))?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .collect();
    let mut foreign: Option<String> = None;
    let manifest = dir.join("manifest.json");
    if manifest.exists() {
        let other = read(&manifest).ok().and_then(|b| {
            let v: serde_json::Value = serde_json::from_slice(&b).ok()?;
            serde_json::from_value::<DatasetConfig>(v.get("config")?.clone()).ok()
        });
        match other {
            Some(c) if c == *cfg => {}
            Some(c) => foreign = Some(format!("a dataset of {}", describe_config(&c))),
            None => foreign = Some("a manifest.json this version cannot read".into()),
        }
    }
    let shards = cfg.shard_count();
    for name in &entries {
        if foreign.is_some() {
            break;
        }
        let Some((k, partial)) = parse_shard_name(name) else {
            continue;
        };
        if partial {
            continue;
        }
        if k >= shards {
            foreign = Some(format!(
                "`{name}`, a shard beyond this dataset's {shards} shards"
            ));
        } else if name.ends_with(".done.json") {
            let rec = read(&dir.join(name)).ok().and_then(|b| {
                let v: serde_json::Value = serde_json::from_slice(&b).ok()?;
                serde_json::from_value::<DatasetConfig>(v.get("config")?.clone()).ok()
            });
            if let Some(c) = rec {
                if c != *cfg {
                    foreign = Some(format!("shards of {}", describe_config(&c)));
                }
            }
        }
    }
    if let Some(what) = foreign {
        if !force {
            return Err(TrainError::Refused {
                path: dir.to_path_buf(),
                message: format!(
                    "holds {what}; refusing to write {} there (use --force to replace it, or another output directory)",
                    describe_config(cfg)
                ),
            });
        }
        for name in &entries {
            if parse_shard_name(name).is_some() || is_manifest_name(name) {
                let p = dir.join(name);
                fs::remove_file(&p).map_err(|e| TrainError::io(&p, e))?;
            }
        }
        return Ok(());
    }
    for name in &entries {
        if let Some((k, true)) = parse_shard_name(name) {
            if mine.contains(&k) {
                let p = dir.join(name);
                fs::remove_file(&p).map_err(|e| TrainError::io(&p, e))?;
            }
        }
    }
    Ok(())
}

/// A tensor being written.
struct Owned {
    dtype: Dtype,
    shape: Vec<usize>,
    data: Vec<u8>,
}

impl View for &Owned {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.data)
    }
    fn data_len(&self) -> usize {
        self.data.len()
    }
}

fn f32_bytes(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(f32::to_le_bytes).collect()
}

/// The safetensors bytes, sentences file and counts of a shard's episodes.
fn encode_shard(
    cfg: &DatasetConfig,
    eps: &[Episode],
) -> Result<(Vec<u8>, Vec<u8>, SplitCountsPair, usize)> {
    let n = eps.len();
    let (h, w, t) = (
        cfg.camera.height as usize,
        cfg.camera.width as usize,
        cfg.demo.steps,
    );
    let mut images = Vec::with_capacity(n * h * w * 3);
    let mut bowls = Vec::with_capacity(n * BOWL_ROWS * BOWL_COLS);
    let mut counts = SplitCountsPair::default();
    let mut resampled = 0usize;
    for e in eps {
        images.extend_from_slice(&e.image);
        for r in 0..BOWL_ROWS {
            match e.scene.bowls.get(r) {
                Some(b) => bowls.extend([
                    b.x as f32,
                    b.y as f32,
                    b.yaw as f32,
                    b.kind.size.index() as f32,
                    b.kind.shape.index() as f32,
                    b.kind.color.index() as f32,
                ]),
                None => bowls.extend([0.0, 0.0, 0.0, -1.0, -1.0, -1.0]),
            }
        }
        counts.add(e.split, condition_code(e.condition));
        resampled += e.resampled as usize;
    }
    let tb = |e: &Episode| *e.scene.target_bowl();
    let tensors: Vec<(&str, Owned)> = vec![
        (
            "images",
            Owned {
                dtype: Dtype::U8,
                shape: vec![n, h, w, 3],
                data: images,
            },
        ),
        (
            "joints",
            Owned {
                dtype: Dtype::F32,
                shape: vec![n, t, 7],
                data: f32_bytes(
                    eps.iter()
                        .flat_map(|e| e.demo.joints.iter().flatten().copied()),
                ),
            },
        ),
        (
            "start_joints",
            Owned {
                dtype: Dtype::F32,
                shape: vec![n, 6],
                data: f32_bytes(
                    eps.iter()
                        .flat_map(|e| e.scene.start_joints.map(|q| q as f32)),
                ),
            },
        ),
        (
            "target",
            Owned {
                dtype: Dtype::F32,
                shape: vec![n, 3],
                data: f32_bytes(eps.iter().flat_map(|e| {
                    let b = tb(e);
                    [b.x as f32, b.y as f32, b.yaw as f32]
                })),
            },
        ),
        (
            "target_kind",
            Owned {
                dtype: Dtype::U8,
                shape: vec![n, 3],
                data: eps
                    .iter()
                    .flat_map(|e| {
                        let k = tb(e).kind;
                        [
                            k.size.index() as u8,
                            k.shape.index() as u8,
                            k.color.index() as u8,
                        ]
                    })
                    .collect(),
            },
        ),
        (
            "target_index",
            Owned {
                dtype: Dtype::U8,
                shape: vec![n],
                data: eps.iter().map(|e| e.scene.target as u8).collect(),
            },
        ),
        (
            "bowls",
            Owned {
                dtype: Dtype::F32,
                shape: vec![n, BOWL_ROWS, BOWL_COLS],
                data: f32_bytes(bowls),
            },
        ),
        (
            "bowl_count",
            Owned {
                dtype: Dtype::U8,
                shape: vec![n],
                data: eps.iter().map(|e| e.scene.bowls.len() as u8).collect(),
            },
        ),
        (
            "condition",
            Owned {
                dtype: Dtype::U8,
                shape: vec![n],
                data: eps.iter().map(|e| condition_code(e.condition)).collect(),
            },
        ),
        (
            "episode",
            Owned {
                dtype: Dtype::I64,
                shape: vec![n],
                data: eps
                    .iter()
                    .flat_map(|e| (e.index as i64).to_le_bytes())
                    .collect(),
            },
        ),
        (
            "split",
            Owned {
                dtype: Dtype::U8,
                shape: vec![n],
                data: eps.iter().map(|e| e.split.code()).collect(),
            },
        ),
        (
            "scene_seed",
            Owned {
                dtype: Dtype::U64,
                shape: vec![n],
                data: eps
                    .iter()
                    .flat_map(|e| e.scene.seed.to_le_bytes())
                    .collect(),
            },
        ),
        (
            "resampled",
            Owned {
                dtype: Dtype::U8,
                shape: vec![n],
                data: eps.iter().map(|e| e.resampled.min(255) as u8).collect(),
            },
        ),
    ];
    let meta: HashMap<String, String> = [(
        "format".to_string(),
        format!("{}/{FORMAT_VERSION}", super::FORMAT),
    )]
    .into();
    let st =
        safetensors::serialize(tensors.iter().map(|(n, t)| (*n, t)), Some(meta)).map_err(|e| {
            TrainError::InvalidArgument {
                what: "shard",
                message: format!("cannot serialize tensors: {e}"),
            }
        })?;
    let mut jsonl = Vec::new();
    for e in eps {
        let rec = SentenceRecord {
            episode: e.index,
            sentence: e.instruction.text.clone(),
            features: e.instruction.features,
            template: e.instruction.template,
            held_out_sentence: e.held_out.as_ref().map(|i| i.text.clone()),
        };
        // Serializing a struct of strings and numbers cannot fail.
        jsonl.extend(serde_json::to_vec(&rec).unwrap_or_default());
        jsonl.push(b'\n');
    }
    Ok((st, jsonl, counts, resampled))
}

/// Generates, encodes and writes shard `k` (data files first, the record last).
fn write_shard(
    dir: &Path,
    cfg: &DatasetConfig,
    robot: &Robot,
    k: usize,
    bar: &ProgressBar,
) -> Result<ShardEntry> {
    let eps: Vec<Episode> = cfg
        .shard_range(k)
        .into_par_iter()
        .map(|i| {
            let e = generate_episode(cfg, robot, i);
            bar.inc(1);
            e
        })
        .collect::<Result<_>>()?;
    let (st, jsonl, counts, resampled) = encode_shard(cfg, &eps)?;
    let (file, sentences, record) = shard_names(k);
    let range = cfg.shard_range(k);
    let entry = ShardEntry {
        file: file.clone(),
        sha256: sha256_hex(&st),
        bytes: st.len() as u64,
        sentences: sentences.clone(),
        sentences_sha256: sha256_hex(&jsonl),
        first_episode: range.start,
        episodes: range.len(),
        resampled,
        counts,
    };
    write_atomic(dir, &file, &st)?;
    write_atomic(dir, &sentences, &jsonl)?;
    let rec = ShardRecord {
        format_version: FORMAT_VERSION,
        config: cfg.clone(),
        index: k,
        shard: entry.clone(),
    };
    write_atomic(dir, &record, &to_json_bytes(&rec))?;
    Ok(entry)
}

/// Writes `manifest.json` if every shard of `cfg` is complete and verified in `dir`
/// (`known` holds entries already verified by this run); returns the missing shards.
fn finalize(
    dir: &Path,
    cfg: &DatasetConfig,
    known: &HashMap<usize, ShardEntry>,
) -> Result<Vec<usize>> {
    let mut entries = Vec::with_capacity(cfg.shard_count());
    let mut missing = Vec::new();
    for k in 0..cfg.shard_count() {
        match known
            .get(&k)
            .cloned()
            .or_else(|| verified_shard(dir, cfg, k))
        {
            Some(e) => entries.push(e),
            None => missing.push(k),
        }
    }
    if missing.is_empty() {
        let m = build_manifest(cfg, entries);
        write_atomic(dir, "manifest.json", &to_json_bytes(&m))?;
    }
    Ok(missing)
}

/// Generates dataset `opts.config` (or part `opts.shard` of it) into `out`.
///
/// Shards already complete in `out` (record matches the config, files match its
/// checksums) are skipped, so an interrupted run resumes where it stopped; every file is
/// written through a temporary name and renamed. When every shard of the dataset is
/// complete afterwards, `manifest.json` is written: the last part of a sharded generation
/// (or a later run without `shard`) completes the dataset. A directory holding files of a
/// different dataset is refused unless `opts.force`. `bar` counts episodes (its length is
/// set here; pass [`ProgressBar::hidden`] for none).
pub fn generate(out: &Path, opts: &GenOptions, bar: &ProgressBar) -> Result<GenReport> {
    let start = Instant::now();
    let cfg = &opts.config;
    cfg.validate()?;
    let n = cfg.shard_count();
    let mine: Vec<usize> = match opts.shard {
        None => (0..n).collect(),
        Some((i, m)) => {
            if m == 0 || i >= m {
                return Err(TrainError::InvalidArgument {
                    what: "shard",
                    message: format!("part {i}/{m}: need 0 <= I < N"),
                });
            }
            (0..n).filter(|k| k % m == i).collect()
        }
    };
    prepare_dir(out, cfg, opts.force, &mine)?;
    let robot = Robot::ur5()?;
    bar.set_length(mine.iter().map(|&k| cfg.shard_range(k).len() as u64).sum());
    let mut report = GenReport {
        shards_total: n,
        ..GenReport::default()
    };
    let mut known = HashMap::new();
    for &k in &mine {
        if let Some(e) = verified_shard(out, cfg, k) {
            bar.inc(e.episodes as u64);
            report.skipped.push(k);
            known.insert(k, e);
            continue;
        }
        let e = write_shard(out, cfg, &robot, k, bar)?;
        report.generated.push(k);
        report.episodes_generated += e.episodes;
        report.resampled += e.resampled;
        known.insert(k, e);
    }
    report.missing = finalize(out, cfg, &known)?;
    report.manifest_written = report.missing.is_empty();
    report.seconds = start.elapsed().as_secs_f64();
    Ok(report)
}

/// Merges the parts of a sharded generation: collects the shards recorded in each
/// directory of `parts` (all must belong to the same dataset), verifies them, copies them
/// into `out` (skipping shards `out` already holds complete) and writes the manifest.
/// Errors when a part holds a damaged shard or shards of another dataset, when two parts
/// disagree about a shard, or when shards are still missing afterwards.
pub fn merge(parts: &[PathBuf], out: &Path, force: bool) -> Result<GenReport> {
    let start = Instant::now();
    let mut found: Vec<(PathBuf, ShardRecord)> = Vec::new();
    for dir in parts {
        let mut names: Vec<String> = fs::read_dir(dir)
            .map_err(|e| TrainError::io(dir, e))?
            .filter_map(|e| e.ok())
            .filter_map(|e| e.file_name().into_string().ok())
            .filter(|n| {
                matches!(parse_shard_name(n), Some((_, false))) && n.ends_with(".done.json")
            })
            .collect();
        names.sort();
        for name in names {
            let path = dir.join(&name);
            let rec: ShardRecord = parse_strict(&path, &read(&path)?)?;
            found.push((dir.clone(), rec));
        }
    }
    let Some((first_dir, first)) = found.first().cloned() else {
        return Err(TrainError::InvalidArgument {
            what: "merge",
            message: format!("no shard records (shard-*.done.json) in {parts:?}"),
        });
    };
    let cfg = first.config.clone();
    cfg.validate()?;
    let mut chosen: HashMap<usize, (PathBuf, ShardEntry)> = HashMap::new();
    for (dir, rec) in &found {
        let path = dir.join(shard_names(rec.index).2);
        if rec.config != cfg {
            return Err(TrainError::corrupt(
                &path,
                format!(
                    "belongs to {}, but {} belongs to {}",
                    describe_config(&rec.config),
                    first_dir.join(shard_names(first.index).2).display(),
                    describe_config(&cfg)
                ),
            ));
        }
        if let Some((other, e)) = chosen.get(&rec.index) {
            if *e != rec.shard {
                return Err(TrainError::corrupt(
                    &path,
                    format!(
                        "disagrees with {} about shard {}",
                        other.display(),
                        rec.index
                    ),
                ));
            }
            continue;
        }
        chosen.insert(rec.index, (dir.clone(), rec.shard.clone()));
    }
    let mut indices: Vec<usize> = chosen.keys().copied().collect();
    indices.sort_unstable();
    prepare_dir(out, &cfg, force, &indices)?;
    let mut report = GenReport {
        shards_total: cfg.shard_count(),
        ..GenReport::default()
    };
    let mut known = HashMap::new();
    for k in indices {
        if let Some(e) = verified_shard(out, &cfg, k) {
            report.skipped.push(k);
            known.insert(k, e);
            continue;
        }
        let (dir, _) = &chosen[&k];
        let Some(e) = verified_shard(dir, &cfg, k) else {
            return Err(TrainError::corrupt(
                dir.join(shard_names(k).0),
                "shard does not match its record (sha256, size or config); regenerate it",
            ));
        };
        let (file, sentences, record) = shard_names(k);
        write_atomic(out, &file, &read(&dir.join(&file))?)?;
        write_atomic(out, &sentences, &read(&dir.join(&sentences))?)?;
        write_atomic(out, &record, &read(&dir.join(&record))?)?;
        report.generated.push(k);
        report.episodes_generated += e.episodes;
        report.resampled += e.resampled;
        known.insert(k, e);
    }
    report.missing = finalize(out, &cfg, &known)?;
    report.manifest_written = report.missing.is_empty();
    report.seconds = start.elapsed().as_secs_f64();
    if !report.manifest_written {
        return Err(TrainError::InvalidArgument {
            what: "merge",
            message: format!(
                "shards {:?} of {} are in none of the parts; generate them (e.g. with --shard) and merge again",
                report.missing,
                report.shards_total
            ),
        });
    }
    Ok(report)
}
