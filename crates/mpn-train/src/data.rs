//! From a dataset directory to what the trainer consumes: in-memory splits with
//! pre-tokenized sentences, the frozen word vectors and the data's camera.

use std::path::Path;

use candle_core::Tensor;
use mpn_sim::{BowlKind, CameraConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::dataset::{DataSplit, Dataset, EpisodeBatch};
use crate::instruct::{describe_absent, Split};
use crate::train::{DataRef, SplitData};
use crate::vocab::{Language, LanguageSpec};
use crate::{Result, TrainError};

/// A dataset ready for training.
pub struct LoadedData {
    /// Training split.
    pub train: SplitData,
    /// Validation split.
    pub validation: SplitData,
    /// The camera the images were rendered with.
    pub camera: CameraConfig,
    /// Trajectory samples T.
    pub steps: usize,
    /// Sample period, seconds.
    pub dt: f64,
    /// Frozen word vectors for the sentence encoder.
    pub embeddings: Tensor,
    /// Identity of the dataset, for the run config.
    pub data_ref: DataRef,
    /// Fingerprint of the tokenizer (vocabulary + settings).
    pub fingerprint: String,
}

/// RNG stream of the training-time invalid commands (outlier exposure), distinct from
/// every stream the dataset and the evaluation draw from a scene seed.
const STREAM_TRAIN_INVALID: u64 = 7;

/// The invalid command of a training episode (outlier exposure): a bowl kind absent from
/// the scene, uniformly among the absent kinds, named by the minimal features no bowl of
/// the scene shares ([`describe_absent`]), in the training vocabulary. A function of the
/// scene seed alone, so the same dataset always gives the same commands.
pub fn training_invalid_command(kinds: &[BowlKind], scene_seed: u64) -> Result<String> {
    let mut rng = ChaCha8Rng::seed_from_u64(scene_seed);
    rng.set_stream(STREAM_TRAIN_INVALID);
    let absent: Vec<BowlKind> = BowlKind::ALL
        .into_iter()
        .filter(|k| !kinds.contains(k))
        .collect();
    let kind = absent
        .get(rng.random_range(0..absent.len().max(1)))
        .copied()
        .ok_or_else(|| TrainError::InvalidArgument {
            what: "scene",
            message: "every bowl kind is in the scene: no invalid command exists".into(),
        })?;
    Ok(describe_absent(kinds, kind, Split::Train, &mut rng)?.text)
}

/// Opens and verifies `dir` (manifest, checksums, shapes) and tokenizes every sentence,
/// plus one invalid command per episode ([`training_invalid_command`]).
pub fn load_training_data(dir: &Path, spec: &LanguageSpec) -> Result<LoadedData> {
    let ds = Dataset::open(dir)?;
    let language = Language::load(spec)?;
    let convert = |b: EpisodeBatch, split: DataSplit| -> Result<SplitData> {
        let encode = |i: usize, s: &str| {
            language.encode(s).map(|e| e.ids).map_err(|e| {
                TrainError::corrupt(
                    dir.join("manifest.json"),
                    format!("{} sentence {i} `{s}`: {e}", split.name()),
                )
            })
        };
        let mut tokens = Vec::with_capacity(b.n * language.sentence_len());
        let mut invalid_tokens = Vec::with_capacity(b.n * language.sentence_len());
        for (i, s) in b.sentences.iter().enumerate() {
            tokens.extend_from_slice(&encode(i, s)?);
            let seed = b.scene_seeds.get(i).copied().unwrap_or(i as u64);
            let invalid = training_invalid_command(&b.kinds(i), seed)?;
            invalid_tokens.extend_from_slice(&encode(i, &invalid)?);
        }
        Ok(SplitData {
            images: b.images,
            hw: (b.h, b.w),
            joints: b.joints,
            steps: b.t,
            tokens,
            invalid_tokens,
            sentence_len: language.sentence_len(),
        })
    };
    let train = ds.split(DataSplit::Train);
    let (steps, dt) = (train.t, train.dt);
    let train = convert(train, DataSplit::Train)?;
    let validation = convert(ds.split(DataSplit::Validation), DataSplit::Validation)?;
    Ok(LoadedData {
        train,
        validation,
        camera: ds.config().camera.clone(),
        steps,
        dt,
        embeddings: language.embeddings()?,
        fingerprint: language.fingerprint(),
        data_ref: DataRef {
            dir: dir.display().to_string(),
            id: ds.config().id(),
        },
    })
}
