//! The dataset reader (`mpn_data::Dataset::open`): a valid 3-episode, 2-shard
//! template dataset is generated once; every input replaces one of its files, chosen by
//! the first byte, and the directory is opened. Must return `Ok` or `Err`, never panic.
//!
//! Selector `data[0] % 6`, the rest of the input is the file's new content:
//! - 0: `manifest.json`, as is;
//! - 1: `manifest.json`, with `config_sha256` recomputed from its `config` when that parses
//!   (so mutations reach the checks behind the checksum);
//! - 2, 3: `shard-0000{0,1}.safetensors`, with the manifest's `sha256` and `bytes` updated;
//! - 4, 5: `shard-0000{0,1}.sentences.jsonl`, with the manifest's `sentences_sha256` updated.
//!
//! `MPN_FUZZ_WRITE_SEEDS=<dir>` writes the template's files as seed inputs into `<dir>`.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use mpn_data::{generate, sha256_hex, DataPreset, Dataset, DatasetConfig, GenOptions, NoProgress};
use serde_json::Value;

struct Template {
    _tmp: tempfile::TempDir,
    /// Where each input is written and opened.
    work: PathBuf,
    manifest: Value,
    shards: [Vec<u8>; 2],
    sentences: [Vec<u8>; 2],
}

fn template() -> &'static Template {
    static T: OnceLock<Template> = OnceLock::new();
    T.get_or_init(|| {
        let tmp = tempfile::tempdir().expect("temp dir");
        let src = tmp.path().join("template");
        let mut preset = DataPreset::tiny()
            .with_episodes(3, Some(1))
            .expect("3 episodes");
        preset.image_size = 8;
        preset.shard_episodes = 2;
        preset.demo.steps = 20;
        let opts = GenOptions {
            config: preset.config(7),
            shard: None,
            force: false,
        };
        generate(&src, &opts, &NoProgress).expect("template generates");
        Dataset::open(&src).expect("template opens");
        let read = |name: &str| std::fs::read(src.join(name)).expect("template file");
        let manifest: Value =
            serde_json::from_slice(&read("manifest.json")).expect("template manifest");
        let t = Template {
            work: tmp.path().join("work"),
            manifest,
            shards: [
                read("shard-00000.safetensors"),
                read("shard-00001.safetensors"),
            ],
            sentences: [
                read("shard-00000.sentences.jsonl"),
                read("shard-00001.sentences.jsonl"),
            ],
            _tmp: tmp,
        };
        std::fs::create_dir_all(&t.work).expect("work dir");
        if let Some(dir) = std::env::var_os("MPN_FUZZ_WRITE_SEEDS") {
            let dir = PathBuf::from(dir);
            std::fs::create_dir_all(&dir).expect("seed dir");
            let m = serde_json::to_vec_pretty(&t.manifest).expect("manifest");
            let seeds: [(&str, u8, &[u8]); 6] = [
                ("manifest", 0, &m),
                ("manifest-fixed", 1, &m),
                ("shard0", 2, &t.shards[0]),
                ("shard1", 3, &t.shards[1]),
                ("sentences0", 4, &t.sentences[0]),
                ("sentences1", 5, &t.sentences[1]),
            ];
            for (name, sel, bytes) in seeds {
                let mut v = vec![sel];
                v.extend_from_slice(bytes);
                std::fs::write(dir.join(name), v).expect("seed");
            }
        }
        t
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, body)) = data.split_first() else {
        return;
    };
    let t = template();
    let mut manifest = t.manifest.clone();
    let mut shards = t.shards.clone();
    let mut sentences = t.sentences.clone();
    let mut raw_manifest = None;
    match sel % 6 {
        0 => raw_manifest = Some(body.to_vec()),
        1 => match serde_json::from_slice::<Value>(body) {
            Ok(mut v) => {
                let id = v
                    .get("config")
                    .cloned()
                    .and_then(|c| serde_json::from_value::<DatasetConfig>(c).ok())
                    .map(|c| c.id());
                if let (Some(id), Some(obj)) = (id, v.as_object_mut()) {
                    obj.insert("config_sha256".into(), Value::String(id));
                }
                manifest = v;
            }
            Err(_) => raw_manifest = Some(body.to_vec()),
        },
        s @ (2 | 3) => {
            let k = (s - 2) as usize;
            shards[k] = body.to_vec();
            if let Some(e) = manifest
                .get_mut("shards")
                .and_then(|s| s.get_mut(k))
                .and_then(Value::as_object_mut)
            {
                e.insert("sha256".into(), Value::String(sha256_hex(body)));
                e.insert("bytes".into(), Value::from(body.len() as u64));
            }
        }
        s => {
            let k = (s - 4) as usize;
            sentences[k] = body.to_vec();
            if let Some(e) = manifest
                .get_mut("shards")
                .and_then(|s| s.get_mut(k))
                .and_then(Value::as_object_mut)
            {
                e.insert("sentences_sha256".into(), Value::String(sha256_hex(body)));
            }
        }
    }
    let manifest_bytes = raw_manifest
        .unwrap_or_else(|| serde_json::to_vec_pretty(&manifest).expect("manifest serializes"));
    let w = &t.work;
    let write = |name: &str, bytes: &[u8]| std::fs::write(w.join(name), bytes).expect("write");
    write("manifest.json", &manifest_bytes);
    for k in 0..2 {
        write(&format!("shard-0000{k}.safetensors"), &shards[k]);
        write(&format!("shard-0000{k}.sentences.jsonl"), &sentences[k]);
    }
    if let Ok(d) = Dataset::open(w) {
        // Whatever opened must be usable: every accessor the loader uses.
        let all = d.all();
        let cfg = d.config().clone();
        for i in 0..d.len() {
            let _ = (
                all.image(i),
                all.trajectory(i),
                all.condition(i),
                all.kinds(i),
            );
            let _ = all.scene(i, &cfg);
        }
        let _ = d.split(mpn_data::DataSplit::Validation);
    }
});
