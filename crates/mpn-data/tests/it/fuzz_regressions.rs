//! Inputs found while fuzzing the dataset reader (`fuzz/`, target `dataset`): each once
//! panicked with an arithmetic overflow in `Dataset::open` (debug and test builds) and must
//! now be an error naming the file. The same inputs, in the fuzz target's format,
//! are `fuzz/seeds/dataset/regression-*`.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use mpn_data::{generate, DataPreset, Dataset, DatasetConfig, GenOptions, NoProgress};
use serde_json::Value;

/// The fuzz target's template: 3 episodes (2 train, 1 validation) in 2 shards, 8 × 8
/// images, 20 samples per trajectory, seed 7.
fn template() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &DIR.get_or_init(|| {
        let t = tempfile::tempdir().unwrap();
        let p = t.path().join("template");
        let mut preset = DataPreset::tiny().with_episodes(3, Some(1)).unwrap();
        preset.image_size = 8;
        preset.shard_episodes = 2;
        preset.demo.steps = 20;
        let opts = GenOptions {
            config: preset.config(7),
            shard: None,
            force: false,
        };
        generate(&p, &opts, &NoProgress).unwrap();
        Dataset::open(&p).unwrap();
        (t, p)
    })
    .1
}

/// Copies the template, edits its manifest with `f`, recomputes `config_sha256` (as the
/// fuzz target's selector 1 does) and returns the error text of opening it (which must fail).
fn open_with_manifest(f: impl FnOnce(&mut Value)) -> String {
    let t = tempfile::tempdir().unwrap();
    for e in std::fs::read_dir(template()).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), t.path().join(e.file_name())).unwrap();
    }
    let p = t.path().join("manifest.json");
    let mut v: Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    f(&mut v);
    let cfg: DatasetConfig = serde_json::from_value(v["config"].clone()).unwrap();
    v["config_sha256"] = Value::String(cfg.id());
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    let e = Dataset::open(t.path()).expect_err("a hostile manifest must not open");
    e.to_string()
}

#[test]
fn episode_counts_that_overflow_are_an_error() {
    // `train_episodes + validation_episodes` overflowed in `DatasetConfig::episodes`.
    let e = open_with_manifest(|v| v["config"]["train_episodes"] = Value::from(u64::MAX));
    assert!(e.contains("manifest.json") && e.contains("episodes"), "{e}");
}

#[test]
fn shard_resample_counts_that_overflow_are_an_error() {
    // The sum of the shards' `resampled` overflowed while rebuilding the manifest.
    let e = open_with_manifest(|v| {
        v["shards"][0]["resampled"] = Value::from(u64::MAX);
        v["shards"][1]["resampled"] = Value::from(1u64);
    });
    assert!(
        e.contains("manifest.json") && e.contains("resampled"),
        "{e}"
    );
}

#[test]
fn shard_condition_counts_that_overflow_are_an_error() {
    // The sum of the shards' per-condition counts overflowed in `SplitCounts::merge`; now
    // the first shard's real counts differ from its entry.
    let e = open_with_manifest(|v| {
        v["shards"][0]["counts"]["train"]["none"] = Value::from(u64::MAX);
        v["shards"][1]["counts"]["train"]["none"] = Value::from(1u64);
    });
    assert!(
        e.contains("shard-00000.safetensors") && e.contains("counts"),
        "{e}"
    );
}
