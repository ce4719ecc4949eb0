//! The checkpoint loader (`mpn_train::MpnPolicy::load`: `config.json` parsing
//! and validation, the language spec, the model build and `train::load_weights`). A tiny
//! valid checkpoint (16 × 16 images, a 8-word 4-d GloVe text file) is built once; every
//! input replaces one of its two files, chosen by the first byte, and the directory is
//! loaded. Must return `Ok` or `Err`, never panic or hang. A checkpoint that loads must act.
//!
//! Selector `data[0] % 2`, the rest of the input is the file's new content:
//! - 0: `config.json` (the text `@GLOVE@` is replaced by the template's vector file path);
//! - 1: `model.safetensors`.
//!
//! `MPN_FUZZ_WRITE_SEEDS=<dir>` writes the template's two files as seed inputs into `<dir>`.
#![no_main]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use libfuzzer_sys::fuzz_target;
use mpn_lang::GloveSource;
use mpn_sim::CameraConfig;
use mpn_eval::{Observation, Policy};
use mpn_train::model::Mpn;
use mpn_train::run::save_weights;
use mpn_train::{MpnPolicy, RunConfig};
use mpn_train::vocab::Language;

const GLOVE_MARK: &str = "@GLOVE@";

struct Template {
    _tmp: tempfile::TempDir,
    glove: String,
    work: PathBuf,
    config: Vec<u8>,
    weights: Vec<u8>,
}

fn template() -> &'static Template {
    static T: OnceLock<Template> = OnceLock::new();
    T.get_or_init(|| {
        let tmp = tempfile::tempdir().expect("temp dir");
        let glove = tmp.path().join("glove.txt");
        let words = ["put", "the", "red", "cube", "into", "bowl", ".", ","];
        let text: String = words
            .iter()
            .enumerate()
            .map(|(i, w)| format!("{w} {} 0.5 -0.25 {}\n", i as f32 * 0.1, 1.0 - i as f32))
            .collect();
        std::fs::write(&glove, text).expect("glove file");
        let toml_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
        let toml = std::fs::read_to_string(&toml_path).expect("tiny.toml");
        let overrides: Vec<String> = [
            "model.hidden=8",
            "model.head_hidden=8",
            "model.dmp.basis=5",
            "model.dmp.steps=20",
            "model.language.embedding_dim=4",
            "model.language.filters=4",
            "model.language.out_dim=4",
            "model.vision.sentence_dim=4",
            "model.vision.image_height=16",
            "model.vision.image_width=16",
            "model.vision.channels=[4, 4]",
            "model.vision.out_dim=8",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let mut cfg = RunConfig::from_toml(&toml, &toml_path, &overrides).expect("tiny config");
        cfg.camera = CameraConfig {
            width: 16,
            height: 16,
            ..CameraConfig::default()
        };
        cfg.language.glove = Some(GloveSource::Text {
            path: glove.clone(),
            dim: Some(4),
        });
        let language = Language::load(&cfg.language).expect("language");
        cfg.language.fingerprint = Some(language.fingerprint());
        let vars = VarMap::new();
        let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
        Mpn::new(&cfg.model, language.embeddings().expect("embeddings"), vb).expect("model");
        let src = tmp.path().join("template");
        std::fs::create_dir_all(&src).expect("template dir");
        save_weights(&vars, &src.join("model.safetensors")).expect("weights");
        let glove_str = glove.to_str().expect("UTF-8 temp path").to_string();
        let config = serde_json::to_string_pretty(&cfg)
            .expect("config")
            .replace(&glove_str, GLOVE_MARK)
            .into_bytes();
        let t = Template {
            work: tmp.path().join("work"),
            glove: glove_str,
            config,
            weights: std::fs::read(src.join("model.safetensors")).expect("weights"),
            _tmp: tmp,
        };
        std::fs::create_dir_all(&t.work).expect("work dir");
        write(&t, &t.config, &t.weights);
        MpnPolicy::load(&t.work).expect("template loads");
        if let Some(dir) = std::env::var_os("MPN_FUZZ_WRITE_SEEDS") {
            let dir = PathBuf::from(dir);
            std::fs::create_dir_all(&dir).expect("seed dir");
            for (name, sel, bytes) in [("config", 0u8, &t.config), ("weights", 1, &t.weights)] {
                let mut v = vec![sel];
                v.extend_from_slice(bytes);
                std::fs::write(dir.join(name), v).expect("seed");
            }
        }
        t
    })
}

fn write(t: &Template, config: &[u8], weights: &[u8]) {
    let config = match std::str::from_utf8(config) {
        Ok(s) => s.replace(GLOVE_MARK, &t.glove).into_bytes(),
        Err(_) => config.to_vec(),
    };
    std::fs::write(t.work.join("config.json"), config).expect("write config");
    std::fs::write(t.work.join("model.safetensors"), weights).expect("write weights");
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, body)) = data.split_first() else {
        return;
    };
    let t = template();
    if sel % 2 == 0 {
        write(t, body, &t.weights);
    } else {
        write(t, &t.config, body);
    }
    if let Ok(p) = MpnPolicy::load(&t.work) {
        let (h, w) = p.image_size();
        if h * w <= 1 << 16 {
            let image = vec![128u8; h * w * 3];
            let obs = [Observation {
                image: &image,
                sentence: "put the red cube into the bowl.",
                start_joints: [0.0, -1.5, 1.9, -2.0, -1.57, 0.0],
            }];
            let _ = p.act(&obs);
            let _ = p.sample_goals(&obs, 2);
        }
    }
});
