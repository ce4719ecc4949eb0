//! From a dataset directory to what the trainer consumes: in-memory splits with
//! pre-tokenized sentences, the frozen word vectors and the data's camera.

use std::path::Path;

use candle_core::Tensor;
use mpn_data::instruct::training_invalid_command;
use mpn_data::{DataSplit, Dataset, EpisodeBatch};
use mpn_sim::CameraConfig;
use serde::{Deserialize, Serialize};

use crate::model::DOFS;
use crate::vocab::{Language, LanguageSpec};
use crate::{Result, TrainError};

/// Identity of the dataset a run was trained on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataRef {
    /// Dataset directory as given.
    pub dir: String,
    /// The dataset's own identity string (preset, seed, size).
    pub id: String,
}

/// A training or validation split in memory, as the trainer consumes it.
pub struct SplitData {
    /// Images, N × H × W × 3, u8.
    pub images: Vec<u8>,
    /// Image height and width.
    pub hw: (usize, usize),
    /// Demonstrations, N × T × 7, raw joint values.
    pub joints: Vec<f32>,
    /// T.
    pub steps: usize,
    /// Token ids, N × l_s.
    pub tokens: Vec<u32>,
    /// Token ids of one invalid command per episode, N × l_s: a command naming a bowl kind
    /// absent from the episode's scene (train vocabulary), for outlier exposure
    /// ([`crate::TrainParams::invalid_per_batch`]). Empty when the split has none.
    pub invalid_tokens: Vec<u32>,
    /// l_s.
    pub sentence_len: usize,
}

impl SplitData {
    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.joints.len() / (self.steps * DOFS).max(1)
    }

    /// Whether the split is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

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
