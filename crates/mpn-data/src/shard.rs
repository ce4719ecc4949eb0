//! One shard on disk: its file names, the encoder (episodes → safetensors bytes +
//! sentences file) and the decoder (bytes → [`EpisodeBatch`] rows, every tensor checked
//! against [`crate::schema`]) side by side, and the check that a shard on disk is complete.

use std::borrow::Cow;
use std::collections::HashMap;
use std::fs;
use std::path::Path;

use safetensors::tensor::View;
use safetensors::{Dtype, SafeTensors};

use crate::batch::EpisodeBatch;
use crate::episode::Episode;
use crate::manifest::{parse_strict, SentenceRecord, ShardEntry, ShardRecord, SplitCountsPair};
use crate::schema::{self, tensor_specs, BOWL_COLS, BOWL_ROWS, FORMAT, FORMAT_VERSION};
use crate::{condition_code, sha256_hex, DataError, DataSplit, DatasetConfig, Result};

/// File names of shard `k`: (tensors, sentences, record).
pub(crate) fn shard_names(k: usize) -> (String, String, String) {
    (
        format!("shard-{k:05}.safetensors"),
        format!("shard-{k:05}.sentences.jsonl"),
        format!("shard-{k:05}.done.json"),
    )
}

/// Shard index of a file name of ours, and whether it is a partial (temporary) file.
pub(crate) fn parse_shard_name(name: &str) -> Option<(usize, bool)> {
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

/// Reads a whole file, naming it on failure.
pub(crate) fn read(path: &Path) -> Result<Vec<u8>> {
    fs::read(path).map_err(|e| DataError::io(path, e))
}

/// The entry of shard `k` in `dir` if its record matches `cfg` and both files match the
/// record's checksums; `None` otherwise (absent, stale, damaged).
pub(crate) fn verified_shard(dir: &Path, cfg: &DatasetConfig, k: usize) -> Option<ShardEntry> {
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
pub(crate) fn encode_shard(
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
            schema::IMAGES,
            Owned {
                dtype: Dtype::U8,
                shape: vec![n, h, w, 3],
                data: images,
            },
        ),
        (
            schema::JOINTS,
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
            schema::START_JOINTS,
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
            schema::TARGET,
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
            schema::TARGET_KIND,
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
            schema::TARGET_INDEX,
            Owned {
                dtype: Dtype::U8,
                shape: vec![n],
                data: eps.iter().map(|e| e.scene.target as u8).collect(),
            },
        ),
        (
            schema::BOWLS,
            Owned {
                dtype: Dtype::F32,
                shape: vec![n, BOWL_ROWS, BOWL_COLS],
                data: f32_bytes(bowls),
            },
        ),
        (
            schema::BOWL_COUNT,
            Owned {
                dtype: Dtype::U8,
                shape: vec![n],
                data: eps.iter().map(|e| e.scene.bowls.len() as u8).collect(),
            },
        ),
        (
            schema::CONDITION,
            Owned {
                dtype: Dtype::U8,
                shape: vec![n],
                data: eps.iter().map(|e| condition_code(e.condition)).collect(),
            },
        ),
        (
            schema::EPISODE,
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
            schema::SPLIT,
            Owned {
                dtype: Dtype::U8,
                shape: vec![n],
                data: eps.iter().map(|e| e.split.code()).collect(),
            },
        ),
        (
            schema::SCENE_SEED,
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
            schema::RESAMPLED,
            Owned {
                dtype: Dtype::U8,
                shape: vec![n],
                data: eps.iter().map(|e| e.resampled.min(255) as u8).collect(),
            },
        ),
    ];
    let meta: HashMap<String, String> =
        [("format".to_string(), format!("{FORMAT}/{FORMAT_VERSION}"))].into();
    let st =
        safetensors::serialize(tensors.iter().map(|(n, t)| (*n, t)), Some(meta)).map_err(|e| {
            DataError::InvalidArgument {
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

pub(crate) fn read_shard(
    path: &Path,
    data: &[u8],
    cfg: &DatasetConfig,
    first: usize,
    n: usize,
    out: &mut EpisodeBatch,
) -> Result<()> {
    let st = SafeTensors::deserialize(data)
        .map_err(|e| DataError::corrupt(path, format!("not a valid safetensors file: {e}")))?;
    let specs = tensor_specs(cfg);
    let mut names: Vec<&str> = st.names();
    names.sort_unstable();
    let want: Vec<&str> = specs.keys().map(String::as_str).collect();
    if names != want {
        return Err(DataError::corrupt(
            path,
            format!("holds tensors {names:?}, expected {want:?}"),
        ));
    }
    let get = |name: &str| -> Result<&[u8]> {
        let spec = &specs[name];
        let view = st
            .tensor(name)
            .map_err(|e| DataError::corrupt(path, format!("tensor `{name}`: {e}")))?;
        let mut shape = vec![n];
        shape.extend_from_slice(&spec.shape);
        let dtype = view.dtype().to_string();
        if dtype != spec.dtype || view.shape() != shape.as_slice() {
            return Err(DataError::corrupt(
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
    let episodes: Vec<u64> = u64s(get(schema::EPISODE)?);
    let splits = get(schema::SPLIT)?.to_vec();
    let conditions = get(schema::CONDITION)?.to_vec();
    let bowl_count = get(schema::BOWL_COUNT)?.to_vec();
    let target_index = get(schema::TARGET_INDEX)?.to_vec();
    let target_kind = get(schema::TARGET_KIND)?.to_vec();
    let bowls = f32s(get(schema::BOWLS)?);
    for j in 0..n {
        let i = first + j;
        let bad = |what: String| Err(DataError::corrupt(path, format!("episode row {j}: {what}")));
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
    out.images.extend_from_slice(get(schema::IMAGES)?);
    out.joints.extend(f32s(get(schema::JOINTS)?));
    out.start_joints.extend(f32s(get(schema::START_JOINTS)?));
    out.target.extend(f32s(get(schema::TARGET)?));
    out.target_kind.extend(target_kind);
    out.target_index.extend(target_index);
    out.bowls.extend(bowls);
    out.bowl_count.extend(bowl_count);
    out.conditions.extend(conditions);
    out.splits.extend(splits);
    out.episodes.extend(episodes);
    out.scene_seeds.extend(u64s(get(schema::SCENE_SEED)?));
    out.resampled.extend_from_slice(get(schema::RESAMPLED)?);
    Ok(())
}

pub(crate) fn read_sentences(
    path: &Path,
    text: &[u8],
    first: usize,
    n: usize,
    out: &mut EpisodeBatch,
) -> Result<()> {
    let text = std::str::from_utf8(text)
        .map_err(|e| DataError::corrupt(path, format!("not UTF-8: {e}")))?;
    let lines: Vec<&str> = text.lines().collect();
    if lines.len() != n {
        return Err(DataError::corrupt(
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
            return Err(DataError::format(
                &at,
                "episode",
                format!("{} but expected {i}", rec.episode),
            ));
        }
        let validation = out.splits[i] == DataSplit::Validation.code();
        if validation != rec.held_out_sentence.is_some() {
            return Err(DataError::format(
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
