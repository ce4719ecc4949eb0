//! The binning task's language and data, with no tensor code: the instruction generator
//! ([`instruct`]: templates, synonym lexicons, minimal naming, a held-out split), every seed
//! and RNG stream ([`seeds`]), and demonstration datasets — presets and the generation
//! config ([`DataPreset`], [`DatasetConfig`]), the on-disk schema ([`schema`], [`Manifest`]),
//! shard encoding and decoding, resumable and shardable generation ([`generate`]),
//! [`merge`] of the parts, and the verifying reader ([`Dataset::open`]).
//!
//! An episode is a sampled scene ([`mpn_sim::sample_scene`]), the scripted demonstration
//! for it ([`mpn_sim::demonstrate`]), the camera image ([`mpn_sim::render`]) and a command
//! naming the target ([`instruct::describe`]). Episode `i` of a dataset with seed `s`
//! depends only on `(s, i)` and the [`DatasetConfig`], never on how generation was split
//! over shards, processes or machines: its scene seed is [`seeds::episode_seed`]`(s, i)`
//! (or [`seeds::scene_seed`]`(s, i, k)` after `k` failed demonstrations), and its condition
//! and sentences come from ChaCha8 streams of that seed.
//!
//! A dataset directory holds `manifest.json` (the [`Manifest`]) and, per shard `k`,
//! `shard-0000k.safetensors` (the tensors), `shard-0000k.sentences.jsonl` (one
//! [`SentenceRecord`] per line) and `shard-0000k.done.json` (the [`ShardRecord`] that
//! marks the shard complete; generation bookkeeping, readers ignore it). The format is
//! described in `docs/dataset.md`. Every file is written through a temporary sibling and
//! renamed ([`atomic`]).

pub mod atomic;
mod batch;
mod config;
mod episode;
mod error;
mod generate;
pub mod instruct;
pub mod lock;
mod manifest;
mod merge;
mod progress;
mod read;
pub mod schema;
pub mod seeds;
mod shard;

pub use batch::EpisodeBatch;
pub use config::{
    condition_code, condition_from_code, sha256_hex, DataPreset, DataSplit, DatasetConfig,
    GENERATOR_VERSION,
};
pub use episode::{generate_episode, Episode};
pub use error::{DataError, Result};
pub use generate::{generate, GenOptions, GenReport};
pub use manifest::{
    ImageInfo, Manifest, SentenceRecord, ShardEntry, ShardRecord, SplitCounts, SplitCountsPair,
};
pub use merge::merge;
pub use progress::{NoProgress, Progress};
pub use read::Dataset;
pub use schema::TensorSpec;
