//! Dataset generation and reading on the tiny preset: determinism, sharding and merging,
//! resuming, refusal to overwrite, the reader's validation, and the seed domains.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use mpn_data::instruct::Features;
use mpn_data::schema::{BOWL_COLS, BOWL_ROWS};
use mpn_data::seeds::{episode_seed, eval_seed, scene_seed};
use mpn_data::{
    generate, merge, DataError, DataPreset, DataSplit, Dataset, DatasetConfig, GenOptions,
    NoProgress,
};
use mpn_sim::Condition;

fn tiny(seed: u64) -> DatasetConfig {
    DataPreset::tiny().config(seed)
}

fn gen(
    dir: &Path,
    cfg: &DatasetConfig,
    shard: Option<(usize, usize)>,
    force: bool,
) -> mpn_data::Result<mpn_data::GenReport> {
    let opts = GenOptions {
        config: cfg.clone(),
        shard,
        force,
    };
    generate(dir, &opts, &NoProgress)
}

/// File name → bytes of every file in `dir`.
/// The dataset's files by name (the writer's `.lock` is bookkeeping, not data).
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .map_or(true, |e| !e.file_name().to_string_lossy().starts_with('.'))
        })
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().into_string().unwrap(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

fn assert_same_files(a: &Path, b: &Path) {
    let (fa, fb) = (files(a), files(b));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (name, bytes) in &fa {
        assert!(
            bytes == &fb[name],
            "{name} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for (name, bytes) in files(from) {
        std::fs::write(to.join(name), bytes).unwrap();
    }
}

/// A tiny dataset generated once per test binary (tests copy it before damaging it).
fn reference() -> &'static Path {
    static DIR: std::sync::OnceLock<(tempfile::TempDir, PathBuf)> = std::sync::OnceLock::new();
    &DIR.get_or_init(|| {
        let t = tempfile::tempdir().unwrap();
        let p = t.path().join("ref");
        let r = gen(&p, &tiny(0), None, false).unwrap();
        assert!(r.manifest_written);
        assert_eq!(r.generated, vec![0, 1, 2, 3]);
        (t, p)
    })
    .1
}

fn err_text(e: DataError) -> String {
    e.to_string()
}

#[test]
fn same_seed_gives_byte_identical_datasets() {
    let t = tempfile::tempdir().unwrap();
    let a = t.path().join("a");
    gen(&a, &tiny(0), None, false).unwrap();
    assert_same_files(&a, reference());
    // Another seed gives other data.
    let b = t.path().join("b");
    gen(&b, &tiny(1), None, false).unwrap();
    let (fa, fb) = (files(&a), files(&b));
    assert_ne!(fa["shard-00000.safetensors"], fb["shard-00000.safetensors"]);
}

#[test]
fn sharded_generation_merges_into_the_unsharded_dataset() {
    let t = tempfile::tempdir().unwrap();
    let (p0, p1, merged, same) = (
        t.path().join("p0"),
        t.path().join("p1"),
        t.path().join("merged"),
        t.path().join("same"),
    );
    let r0 = gen(&p0, &tiny(0), Some((0, 2)), false).unwrap();
    assert_eq!(r0.generated, vec![0, 2]);
    assert_eq!(r0.missing, vec![1, 3]);
    assert!(!r0.manifest_written && !p0.join("manifest.json").exists());
    let r1 = gen(&p1, &tiny(0), Some((1, 2)), false).unwrap();
    assert_eq!(r1.generated, vec![1, 3]);
    // Merging only one part is an error that names the missing shards.
    let e = merge(std::slice::from_ref(&p0), &t.path().join("half"), false).unwrap_err();
    assert!(err_text(e).contains("[1, 3]"));
    let r = merge(&[p0.clone(), p1.clone()], &merged, false).unwrap();
    assert!(r.manifest_written);
    assert_same_files(&merged, reference());
    // Both parts in one directory: the second part completes the dataset.
    gen(&same, &tiny(0), Some((1, 2)), false).unwrap();
    let r = gen(&same, &tiny(0), Some((0, 2)), false).unwrap();
    assert!(r.manifest_written);
    assert_same_files(&same, reference());
    // Parts of different datasets do not merge.
    let other = t.path().join("other");
    gen(&other, &tiny(5), Some((1, 2)), false).unwrap();
    let e = merge(&[p0, other], &t.path().join("bad"), false).unwrap_err();
    assert!(matches!(e, DataError::Corrupt { .. }), "{e}");
}

#[test]
fn rerun_skips_verified_shards_and_repairs_damaged_ones() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("d");
    copy_dir(reference(), &d);
    // Interrupted run: shard 1 damaged, shard 2 without its completion record, and a
    // temporary file left behind.
    let s1 = d.join("shard-00001.safetensors");
    let mut bytes = std::fs::read(&s1).unwrap();
    bytes.truncate(bytes.len() / 2);
    std::fs::write(&s1, bytes).unwrap();
    std::fs::remove_file(d.join("shard-00002.done.json")).unwrap();
    std::fs::write(d.join("shard-00003.safetensors.tmp-999"), b"partial").unwrap();
    let r = gen(&d, &tiny(0), None, false).unwrap();
    assert_eq!(r.skipped, vec![0, 3]);
    assert_eq!(r.generated, vec![1, 2]);
    assert_same_files(&d, reference());
    // A complete dataset: nothing to do, same bytes.
    let r = gen(&d, &tiny(0), None, false).unwrap();
    assert_eq!(r.generated, Vec::<usize>::new());
    assert_same_files(&d, reference());
}

#[test]
fn another_dataset_is_not_overwritten_without_force() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("d");
    copy_dir(reference(), &d);
    let quick = DataPreset::quick()
        .with_episodes(20, None)
        .unwrap()
        .config(0);
    for cfg in [tiny(1), quick.clone()] {
        let e = gen(&d, &cfg, None, false).unwrap_err();
        let msg = err_text(e);
        assert!(
            msg.contains("--force") && msg.contains("preset `tiny` seed 0"),
            "{msg}"
        );
        assert_same_files(&d, reference());
    }
    // Also a part of another dataset (no manifest yet) is protected.
    let p = t.path().join("part");
    gen(&p, &tiny(0), Some((0, 2)), false).unwrap();
    assert!(matches!(
        gen(&p, &tiny(2), Some((1, 2)), false),
        Err(DataError::Refused { .. })
    ));
    // With force the old dataset is replaced, foreign files are kept.
    std::fs::write(d.join("notes.txt"), b"mine").unwrap();
    let r = gen(&d, &quick, None, true).unwrap();
    assert!(r.manifest_written);
    let ds = Dataset::open(&d).unwrap();
    assert_eq!(ds.config().preset, "quick");
    assert_eq!(ds.len(), 20);
    assert!(d.join("notes.txt").exists());
    assert!(!d.join("shard-00003.safetensors").exists());
}

#[test]
fn reader_loads_consistent_episodes() {
    let ds = Dataset::open(reference()).unwrap();
    let m = ds.manifest();
    assert_eq!(m.episodes, 64);
    assert_eq!((m.counts.train.total, m.counts.validation.total), (56, 8));
    let c = m.counts.train;
    assert_eq!(c.none + c.color + c.size + c.shape, 56);
    let train = ds.split(DataSplit::Train);
    let val = ds.split(DataSplit::Validation);
    assert_eq!((train.n, val.n), (56, 8));
    assert_eq!((train.h, train.w, train.t), (64, 64, 200));
    assert_eq!(train.images.len(), 56 * 64 * 64 * 3);
    assert_eq!(train.joints.len(), 56 * 200 * 7);
    assert_eq!(val.episodes, (56..64).collect::<Vec<u64>>());
    assert!(train.held_out_sentences.iter().all(Option::is_none));
    assert!(val.held_out_sentences.iter().all(Option::is_some));
    let cfg = ds.config().clone();
    let all = ds.all();
    for i in 0..all.n {
        // The trajectory starts at the start state, ends with the gripper open.
        let traj = all.trajectory(i);
        assert_eq!(&traj[..6], &all.start_joints[i * 6..i * 6 + 6]);
        assert_eq!(traj[6], 1.0);
        assert_eq!(traj[traj.len() - 1], 0.0);
        // The stored scene is the one its seed gives.
        let scene = all.scene(i, &cfg).unwrap();
        assert_eq!(scene.kinds(), all.kinds(i));
        assert_eq!(scene.target, all.target_index[i] as usize);
        let tb = scene.target_bowl();
        assert!((tb.x as f32 - all.target[i * 3]).abs() < 1e-6);
        let row = &all.bowls[i * BOWL_ROWS * BOWL_COLS..][..BOWL_ROWS * BOWL_COLS];
        assert!(row[scene.bowls.len() * BOWL_COLS..]
            .chunks(6)
            .all(|r| r[3] == -1.0));
        if all.resampled[i] == 0 {
            assert_eq!(all.scene_seeds[i], episode_seed(0, i as u64));
        }
        // The sentence names a minimal / the condition's feature set of the target.
        let kinds = scene.kinds();
        let f = all.features[i];
        assert!(f.identifies(&kinds, scene.target), "{}", all.sentences[i]);
        match all.condition(i) {
            Some(c) => {
                assert_eq!(f, Features::only(c));
                assert!(mpn_sim::condition_holds(&kinds, scene.target, c));
            }
            None => {
                assert!(mpn_data::instruct::minimal_feature_sets(&kinds, scene.target).contains(&f))
            }
        }
        // The image is not blank.
        assert!(all.image(i).iter().any(|&b| b != all.image(i)[0]));
    }
    let conds: HashSet<Option<Condition>> = (0..all.n).map(|i| all.condition(i)).collect();
    assert_eq!(conds.len(), 4);
}

/// Opens a copy of the reference dataset damaged by `damage` and returns the error text.
fn open_damaged(damage: impl FnOnce(&Path)) -> String {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("d");
    copy_dir(reference(), &d);
    damage(&d);
    err_text(Dataset::open(&d).unwrap_err())
}

fn edit_manifest(d: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = d.join("manifest.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

#[test]
fn reader_rejects_damaged_datasets_naming_the_file() {
    // Truncated shard.
    let msg = open_damaged(|d| {
        let p = d.join("shard-00002.safetensors");
        let b = std::fs::read(&p).unwrap();
        std::fs::write(&p, &b[..b.len() - 100]).unwrap();
    });
    assert!(
        msg.contains("shard-00002.safetensors") && msg.contains("bytes"),
        "{msg}"
    );
    // Same size, one flipped byte.
    let msg = open_damaged(|d| {
        let p = d.join("shard-00001.safetensors");
        let mut b = std::fs::read(&p).unwrap();
        let n = b.len();
        b[n - 1] ^= 0xff;
        std::fs::write(&p, b).unwrap();
    });
    assert!(
        msg.contains("shard-00001.safetensors") && msg.contains("sha256"),
        "{msg}"
    );
    // A manifest whose sha256 does not match the shard.
    let msg = open_damaged(|d| {
        edit_manifest(d, |v| v["shards"][3]["sha256"] = "00".repeat(32).into());
    });
    assert!(
        msg.contains("shard-00003.safetensors") && msg.contains("sha256"),
        "{msg}"
    );
    // Damaged sentences file.
    let msg = open_damaged(|d| {
        let p = d.join("shard-00000.sentences.jsonl");
        let b = std::fs::read(&p).unwrap();
        std::fs::write(&p, &b[..b.len() / 2]).unwrap();
    });
    assert!(msg.contains("shard-00000.sentences.jsonl"), "{msg}");
    // Missing shard.
    let msg = open_damaged(|d| std::fs::remove_file(d.join("shard-00001.safetensors")).unwrap());
    assert!(msg.contains("shard-00001.safetensors"), "{msg}");
    // Unknown field, also nested in the sim's camera config.
    let msg = open_damaged(|d| edit_manifest(d, |v| v["extra"] = 1.into()));
    assert!(
        msg.contains("manifest.json") && msg.contains("`extra`"),
        "{msg}"
    );
    let msg = open_damaged(|d| edit_manifest(d, |v| v["config"]["camera"]["zoom"] = 2.into()));
    assert!(
        msg.contains("`config.camera.zoom`") && msg.contains("unknown"),
        "{msg}"
    );
    // Missing field, wrong version, truncated manifest, inconsistent counts.
    let msg = open_damaged(|d| edit_manifest(d, |v| drop(v.as_object_mut().unwrap().remove("dt"))));
    assert!(msg.contains("`dt`") && msg.contains("missing"), "{msg}");
    let msg = open_damaged(|d| edit_manifest(d, |v| v["format_version"] = 9.into()));
    assert!(msg.contains("format_version"), "{msg}");
    let msg = open_damaged(|d| {
        let p = d.join("manifest.json");
        let b = std::fs::read(&p).unwrap();
        std::fs::write(&p, &b[..b.len() / 2]).unwrap();
    });
    assert!(
        msg.contains("manifest.json") && msg.contains("JSON"),
        "{msg}"
    );
    let msg = open_damaged(|d| {
        edit_manifest(d, |v| {
            let n = v["counts"]["train"]["none"].as_u64().unwrap();
            v["counts"]["train"]["none"] = (n + 1).into();
            let c = v["counts"]["train"]["color"].as_u64().unwrap();
            v["counts"]["train"]["color"] = (c - 1).into();
        })
    });
    assert!(
        msg.contains("manifest.json") && msg.contains("counts"),
        "{msg}"
    );
    // A shard swapped with another one (valid file, checksums updated): episode indices
    // give it away.
    let msg = open_damaged(|d| {
        let m: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join("manifest.json")).unwrap()).unwrap();
        std::fs::copy(
            d.join("shard-00000.safetensors"),
            d.join("shard-00001.safetensors"),
        )
        .unwrap();
        let sha = m["shards"][0]["sha256"].clone();
        edit_manifest(d, |v| v["shards"][1]["sha256"] = sha);
    });
    assert!(
        msg.contains("shard-00001.safetensors") && msg.contains("episode"),
        "{msg}"
    );
}

#[test]
fn eval_seeds_never_coincide_with_training_seeds() {
    for seed in [0u64, 1, 0xdead_beef] {
        let mut train: HashSet<u64> = HashSet::new();
        for i in 0..250_000u64 {
            for attempt in 0..4 {
                assert!(
                    train.insert(scene_seed(seed, i, attempt)),
                    "train collision at {i}/{attempt}"
                );
            }
        }
        assert_eq!(episode_seed(seed, 17), scene_seed(seed, 17, 0));
        let mut eval: HashSet<u64> = HashSet::new();
        for tag in 0..8u8 {
            for i in 0..40_000u64 {
                let s = eval_seed(seed, tag, i);
                assert!(
                    !train.contains(&s),
                    "eval seed {tag}/{i} is a training seed"
                );
                assert!(eval.insert(s), "eval collision at {tag}/{i}");
            }
        }
    }
    // Different dataset seeds give different episodes.
    assert_ne!(episode_seed(0, 0), episode_seed(1, 0));
}

#[test]
fn failed_demonstrations_are_resampled_deterministically() {
    // A high approach waypoint makes some scenes undemonstrable (IK branch jumps).
    let mut p = DataPreset::tiny().with_episodes(32, Some(4)).unwrap();
    p.demo.approach_height = 0.45;
    let cfg = p.config(0);
    let t = tempfile::tempdir().unwrap();
    let r = gen(t.path(), &cfg, None, false).unwrap();
    assert!(r.resampled > 0, "expected some resamples");
    let ds = Dataset::open(t.path()).unwrap();
    assert_eq!(ds.manifest().resampled, r.resampled);
    let all = ds.all();
    let total: usize = all.resampled.iter().map(|&k| k as usize).sum();
    assert_eq!(total, r.resampled);
    for i in 0..all.n {
        let k = all.resampled[i] as u32;
        assert_eq!(
            all.scene_seeds[i],
            scene_seed(0, i as u64, k),
            "episode {i}"
        );
    }
    // No demonstrable scene at all: a clear error, no dataset files left behind.
    p.demo.approach_height = 0.6;
    let cfg = p.with_episodes(1, Some(0)).unwrap().config(0);
    let d = t.path().join("bad");
    let e = gen(&d, &cfg, None, false).unwrap_err();
    assert!(err_text(e).contains("no demonstrable scene"));
    assert!(files(&d).is_empty(), "{:?}", files(&d).keys());
}
