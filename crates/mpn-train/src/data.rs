//! From a dataset directory to what the trainer consumes: in-memory splits with
//! pre-tokenized sentences, the frozen word vectors and the data's camera.

use std::path::Path;

use candle_core::Tensor;
use mpn_sim::CameraConfig;

use crate::dataset::{DataSplit, Dataset, EpisodeBatch};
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

/// Opens and verifies `dir` (manifest, checksums, shapes) and tokenizes every sentence.
pub fn load_training_data(dir: &Path, spec: &LanguageSpec) -> Result<LoadedData> {
    let ds = Dataset::open(dir)?;
    let language = Language::load(spec)?;
    let convert = |b: EpisodeBatch, split: DataSplit| -> Result<SplitData> {
        let mut tokens = Vec::with_capacity(b.n * language.sentence_len());
        for (i, s) in b.sentences.iter().enumerate() {
            let enc = language.encode(s).map_err(|e| {
                TrainError::corrupt(
                    dir.join("manifest.json"),
                    format!("{} sentence {i} `{s}`: {e}", split.name()),
                )
            })?;
            tokens.extend_from_slice(&enc.ids);
        }
        Ok(SplitData {
            images: b.images,
            hw: (b.h, b.w),
            joints: b.joints,
            steps: b.t,
            tokens,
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
