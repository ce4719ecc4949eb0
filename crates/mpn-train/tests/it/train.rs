//! Training: exact resume, divergence detection, config errors, corrupt checkpoints.

use std::path::{Path, PathBuf};

use mpn_data::{generate, DataPreset, GenOptions, NoProgress};
use mpn_train::data::{load_training_data, LoadedData};
use mpn_train::run::TrainerState;
use mpn_train::{train, MpnPolicy, RunConfig, TrainError, TrainOptions};

fn config_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/configs/tiny.toml")
}

pub(crate) fn config(overrides: &[&str]) -> Result<RunConfig, TrainError> {
    let text = std::fs::read_to_string(config_path()).unwrap();
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    RunConfig::from_toml(&text, &config_path(), &o)
}

fn data(dir: &Path) -> LoadedData {
    let preset = DataPreset::tiny().with_episodes(20, Some(4)).unwrap();
    let opts = GenOptions {
        config: preset.config(11),
        shard: None,
        force: false,
    };
    generate(dir, &opts, &NoProgress).unwrap();
    load_training_data(dir, &config(&[]).unwrap().language).unwrap()
}

fn run(
    d: &LoadedData,
    out: &Path,
    overrides: &[&str],
    resume: bool,
    max_epochs_now: Option<usize>,
) -> Result<mpn_train::TrainSummary, TrainError> {
    let mut cfg = config(overrides)?;
    cfg.camera = d.camera.clone();
    cfg.language.fingerprint = Some(d.fingerprint.clone());
    train(
        &cfg,
        &d.train,
        &d.validation,
        Some(d.data_ref.clone()),
        TrainOptions {
            out,
            resume,
            embeddings: d.embeddings.clone(),
            progress: &NoProgress,
            on_step: None,
            max_epochs_now,
        },
    )
}

#[test]
fn an_interrupted_and_resumed_run_continues_where_it_stopped() {
    let tmp = tempfile::tempdir().unwrap();
    let d = data(&tmp.path().join("data"));
    let straight = tmp.path().join("straight");
    let s1 = run(&d, &straight, &["train.epochs=3"], false, None).unwrap();
    let sliced = tmp.path().join("sliced");
    run(&d, &sliced, &["train.epochs=3"], false, Some(1)).unwrap();
    let st: TrainerState =
        serde_json::from_str(&std::fs::read_to_string(sliced.join("state.json")).unwrap()).unwrap();
    assert_eq!(st.epoch, 1);
    let s2 = run(&d, &sliced, &["train.epochs=3"], true, None).unwrap();
    assert_eq!(
        (s2.epochs, s2.steps),
        (s1.epochs, s1.steps),
        "the step count continues the first run"
    );
    let metrics = |p: &Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(p.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let (a, b) = (metrics(&straight), metrics(&sliced));
    assert_eq!(
        b.len(),
        3,
        "one metrics line per epoch, none lost or repeated"
    );
    // Bit-exact: every epoch's losses and the final weights equal the uninterrupted run's.
    for (x, y) in a.iter().zip(&b) {
        for key in ["train_loss", "val_loss", "val_trajectory", "val_goal", "lr"] {
            assert_eq!(x[key], y[key], "{key} at epoch {}", x["epoch"]);
        }
    }
    assert_eq!(
        std::fs::read(straight.join("model.safetensors")).unwrap(),
        std::fs::read(sliced.join("model.safetensors")).unwrap(),
        "the resumed run's weights are byte-identical to the uninterrupted run's"
    );
    MpnPolicy::load(&sliced).unwrap();
}

#[test]
fn encoder_dropout_draws_from_the_seeded_stream() {
    // Non-zero dropout in both encoders: two runs with the same seed end with the same
    // weights, and the dropout really acts (the weights differ from a run without it).
    let tmp = tempfile::tempdir().unwrap();
    let d = data(&tmp.path().join("data"));
    let dropout = [
        "train.epochs=1",
        "train.batch_size=4",
        "model.language.dropout=0.3",
        "model.vision.dropout=0.3",
    ];
    let weights = |name: &str, overrides: &[&str]| {
        let out = tmp.path().join(name);
        let s = run(&d, &out, overrides, false, None).unwrap();
        assert!(s.steps >= 3, "{} steps", s.steps);
        std::fs::read(out.join("model.safetensors")).unwrap()
    };
    let a = weights("a", &dropout);
    assert!(
        a == weights("b", &dropout),
        "the same seed must give byte-identical weights with encoder dropout on"
    );
    assert!(
        a != weights("off", &dropout[..2]),
        "encoder dropout had no effect"
    );
}

#[test]
fn a_second_run_into_the_same_directory_needs_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let d = data(&tmp.path().join("data"));
    let out = tmp.path().join("run");
    run(&d, &out, &["train.epochs=1"], false, None).unwrap();
    let err = run(&d, &out, &["train.epochs=1"], false, None).unwrap_err();
    assert!(
        matches!(err, TrainError::Refused { .. }) && err.to_string().contains("--resume"),
        "{err}"
    );
    let err = run(&d, &out, &["train.epochs=2", "model.hidden=8"], true, None).unwrap_err();
    assert!(err.to_string().contains("model config differs"), "{err}");
}

#[test]
fn divergence_is_reported_and_the_last_good_checkpoint_is_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let d = data(&tmp.path().join("data"));
    let out = tmp.path().join("run");
    run(&d, &out, &["train.epochs=1"], false, None).unwrap();
    let good = std::fs::read(out.join("model.safetensors")).unwrap();
    let err = run(
        &d,
        &out,
        &[
            "train.epochs=4",
            "train.lr=1e30",
            "train.grad_clip=0.0",
            "train.warmup_steps=0",
        ],
        true,
        None,
    )
    .unwrap_err();
    assert!(matches!(err, TrainError::NotConverging(_)), "{err}");
    assert!(err.to_string().contains("model.safetensors"), "{err}");
    // The checkpoint on disk is a complete, loadable one (the last finished epoch).
    let now = std::fs::read(out.join("model.safetensors")).unwrap();
    assert!(now == good || MpnPolicy::load(&out).is_ok());
}

#[test]
fn config_errors_name_the_field() {
    let e = config(&["train.lrr=1"]).unwrap_err().to_string();
    assert!(e.contains("train.lrr"), "{e}");
    let e = config(&["train.batch_size=0"]).unwrap_err().to_string();
    assert!(
        e.contains("train.batch_size") && e.contains("tiny.toml"),
        "{e}"
    );
    let e = config(&["model.dropout=1.5"]).unwrap_err().to_string();
    assert!(e.contains("dropout"), "{e}");
    let e = config(&["model.sentence_dropout=1.0"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("sentence_dropout"), "{e}");
    let e = config(&["model.embedding_dropout=-0.1"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("embedding_dropout"), "{e}");
    // The ablation switches parse and reach the model config.
    let c = config(&[
        "model.vision.sentence_channel=false",
        "model.sentence_dropout=0.2",
    ])
    .unwrap();
    assert!(!c.model.vision.sentence_channel);
    assert_eq!(c.model.sentence_dropout, 0.2);
    let text = std::fs::read_to_string(config_path())
        .unwrap()
        .replace("[train]", "[train]\nbogus = 1");
    let e = RunConfig::from_toml(&text, &config_path(), &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("bogus") && e.contains("tiny.toml"), "{e}");
}

#[test]
fn corrupt_checkpoints_are_rejected_with_the_file_named() {
    let tmp = tempfile::tempdir().unwrap();
    let d = data(&tmp.path().join("data"));
    let out = tmp.path().join("run");
    run(&d, &out, &["train.epochs=1"], false, None).unwrap();
    assert_inference_builds_no_graph(&MpnPolicy::load(&out).unwrap());
    let weights = out.join("model.safetensors");
    let original = std::fs::read(&weights).unwrap();
    let expect_err = |what: &str| {
        let e = MpnPolicy::load(&out)
            .err()
            .unwrap_or_else(|| panic!("{what}: loaded"))
            .to_string();
        assert!(e.contains("model.safetensors"), "{what}: {e}");
    };
    // Truncated.
    std::fs::write(&weights, &original[..original.len() / 2]).unwrap();
    expect_err("truncated");
    // Header garbage.
    let mut flipped = original.clone();
    flipped[10] ^= 0xFF;
    std::fs::write(&weights, &flipped).unwrap();
    expect_err("bit-flipped header");
    // A NaN in the data: flip exponent bits of the last f32.
    let mut nan = original.clone();
    let n = nan.len();
    nan[n - 1] = 0x7F;
    nan[n - 2] = 0xC0;
    std::fs::write(&weights, &nan).unwrap();
    expect_err("non-finite weight");
    // Another model's weights (wrong shapes / missing tensors).
    let other = tmp.path().join("other");
    run(
        &d,
        &other,
        &["train.epochs=1", "model.hidden=16"],
        false,
        None,
    )
    .unwrap();
    std::fs::copy(other.join("model.safetensors"), &weights).unwrap();
    expect_err("wrong shapes");
    // Missing file.
    std::fs::remove_file(&weights).unwrap();
    expect_err("missing");
    // Config that does not parse.
    std::fs::write(&weights, &original).unwrap();
    std::fs::write(out.join("config.json"), "{\"model\": 3}").unwrap();
    let e = MpnPolicy::load(&out).err().unwrap().to_string();
    assert!(e.contains("config.json"), "{e}");
}

#[test]
fn parameter_count_matches_the_built_model_and_bounds_hostile_sizes() {
    use candle_core::{DType, Device, Tensor};
    use candle_nn::{VarBuilder, VarMap};
    use mpn_train::model::Mpn;
    let paper = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/configs/paper.toml");
    let paper_text = std::fs::read_to_string(&paper).unwrap();
    let variants: [&[&str]; 4] = [
        &[],
        &["model.vision.sentence_channel=false"],
        &[
            "model.vision.pooling=\"flatten\"",
            "model.vision.film=false",
        ],
        &["model.vision.pooling=\"global_avg\"", "model.dmp.basis=10"],
    ];
    for overrides in variants {
        let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        for (text, path) in [
            (
                std::fs::read_to_string(config_path()).unwrap(),
                config_path(),
            ),
            (paper_text.clone(), paper.clone()),
        ] {
            let cfg = RunConfig::from_toml(&text, &path, &o).unwrap().model;
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
            let emb =
                Tensor::zeros((10, cfg.language.embedding_dim), DType::F32, &Device::Cpu).unwrap();
            Mpn::new(&cfg, emb, vb).unwrap();
            let built: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum();
            assert_eq!(
                cfg.parameter_count(),
                built as f64,
                "{path:?} {overrides:?}"
            );
        }
    }
    // A config.json asking for terabytes is an error naming the field, before allocating.
    for (field, value) in [
        ("model.hidden", "100000000000"),
        ("model.head_hidden", "100000000000"),
        ("model.dmp.basis", "100000000"),
        ("model.vision.channels", "[16, 32, 100000000]"),
        ("model.language.filters", "100000000"),
    ] {
        let e = config(&[&format!("{field}={value}")])
            .unwrap_err()
            .to_string();
        let leaf = field.trim_start_matches("model.");
        assert!(e.contains(leaf) && e.contains("limit"), "{field}: {e}");
    }
    // Within the per-field limit but too many parameters in total.
    let e = config(&["model.hidden=60000", "model.head_hidden=60000"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("parameters"), "{e}");
}

#[test]
fn training_invalid_commands_name_a_kind_absent_from_the_scene_and_are_reproducible() {
    use mpn_data::instruct::training_invalid_command;
    use mpn_data::{DataSplit, Dataset};
    use mpn_eval::parse_target;
    let tmp = tempfile::tempdir().unwrap();
    let d = data(tmp.path());
    let ds = Dataset::open(tmp.path()).unwrap();
    let b = ds.split(DataSplit::Train);
    let mut distinct = std::collections::BTreeSet::new();
    for i in 0..b.n {
        let kinds = b.kinds(i);
        let s = training_invalid_command(&kinds, b.scene_seeds[i]).unwrap();
        assert_eq!(
            s,
            training_invalid_command(&kinds, b.scene_seeds[i]).unwrap()
        );
        let named = parse_target(&s);
        assert!(named.names_bowl(), "`{s}` names no bowl");
        assert!(
            kinds.iter().all(|k| !named.fits(*k)),
            "`{s}` fits a bowl of {kinds:?}"
        );
        assert_ne!(s, b.sentences[i]);
        distinct.insert(s);
    }
    assert!(
        distinct.len() > b.n / 2,
        "{} distinct of {}",
        distinct.len(),
        b.n
    );
    // The loader tokenized exactly these commands, one row per episode.
    let l = d.train.sentence_len;
    assert_eq!(d.train.invalid_tokens.len(), d.train.len() * l);
    assert_ne!(d.train.invalid_tokens, d.train.tokens);
}

#[test]
fn the_invalid_spread_hinge_is_zero_past_the_margin_and_pushes_close_pairs_apart() {
    use candle_core::{Device, Tensor, Var};
    use mpn_train::loss::invalid_spread_hinge;
    let dev = Device::Cpu;
    // Two observations (rows 0/2 and 1/3): the first pair identical, the second 1.0 apart
    // on every joint (the gripper column differs too but is not counted).
    let goals = Var::from_tensor(
        &Tensor::new(
            &[
                [0.1f32, 0.2, 0.3, 0.4, 0.5, 0.6, 0.0],
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 9.0],
                [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0],
            ],
            &dev,
        )
        .unwrap(),
    )
    .unwrap();
    let h = invalid_spread_hinge(goals.as_tensor(), 0.5).unwrap();
    // Pair 0: 0.5² = 0.25; pair 1: past the margin, 0. Mean 0.125.
    assert!((h.to_scalar::<f32>().unwrap() - 0.125).abs() < 1e-6);
    let g = h.backward().unwrap();
    let grad = g.get(goals.as_tensor()).unwrap().to_vec2::<f32>().unwrap();
    // The identical pair has a zero difference, so no direction yet; the far pair no
    // gradient at all; the gripper never.
    assert!(grad.iter().flatten().all(|x| *x == 0.0));
    // A close pair is pushed apart: the gradient on row 0 points away from row 2.
    let close = Var::from_tensor(
        &Tensor::new(
            &[
                [0.1f32, 0., 0., 0., 0., 0., 0.],
                [0.0, 0., 0., 0., 0., 0., 0.],
            ],
            &dev,
        )
        .unwrap(),
    )
    .unwrap();
    let g = invalid_spread_hinge(close.as_tensor(), 0.5)
        .unwrap()
        .backward()
        .unwrap();
    let grad = g.get(close.as_tensor()).unwrap().to_vec2::<f32>().unwrap();
    assert!(grad[0][0] < 0.0 && grad[1][0] > 0.0, "{grad:?}");
    assert_eq!(grad[0][6], 0.0);
}

#[test]
fn outlier_exposure_trains_records_its_hinge_and_is_bounded_by_the_batch() {
    let tmp = tempfile::tempdir().unwrap();
    let d = data(&tmp.path().join("data"));
    let out = tmp.path().join("run");
    run(
        &d,
        &out,
        &["train.epochs=1", "train.invalid_per_batch=2"],
        false,
        None,
    )
    .unwrap();
    let m = mpn_train::metrics::read_metrics(&out.join("metrics.jsonl")).unwrap();
    assert!(
        m[0].train_invalid > 0.0 && m[0].train_invalid.is_finite(),
        "{m:?}"
    );
    // Off by default: the hinge is 0.
    let off = tmp.path().join("off");
    run(&d, &off, &["train.epochs=1"], false, None).unwrap();
    let m = mpn_train::metrics::read_metrics(&off.join("metrics.jsonl")).unwrap();
    assert_eq!(m[0].train_invalid, 0.0);
    for (set, field) in [
        ("train.invalid_per_batch=100000", "train.invalid_per_batch"),
        ("train.invalid_margin=0", "train.invalid_margin"),
        ("train.invalid_weight=-1", "train.invalid_weight"),
    ] {
        let e = config(&[set]).unwrap_err().to_string();
        assert!(e.contains(field), "{set}: {e}");
    }
}

#[test]
fn the_landing_term_trains_and_is_recorded_where_the_presets_ask_for_it() {
    let tmp = tempfile::tempdir().unwrap();
    let d = data(&tmp.path().join("data"));
    let (on, off) = (tmp.path().join("on"), tmp.path().join("off"));
    run(
        &d,
        &on,
        &["train.epochs=1", "train.landing_loss_weight=0.003"],
        false,
        None,
    )
    .unwrap();
    run(&d, &off, &["train.epochs=1"], false, None).unwrap();
    let m_on = mpn_train::metrics::read_metrics(&on.join("metrics.jsonl")).unwrap();
    let m_off = mpn_train::metrics::read_metrics(&off.join("metrics.jsonl")).unwrap();
    // An untrained goal lands centimetres from the demonstrated one.
    let cm2 = m_on[0].train_landing_cm2;
    assert!(cm2.is_finite() && cm2 > 1.0, "{m_on:?}");
    assert_eq!(m_off[0].train_landing_cm2, 0.0);
    // The validation total carries the weighted term on top of the joint-space ones.
    let joint = |m: &mpn_train::metrics::EpochMetrics| m.val_trajectory + m.val_goal;
    assert!(m_on[0].val_loss > joint(&m_on[0]), "{m_on:?}");
    assert!(
        (m_off[0].val_loss - joint(&m_off[0])).abs() < 1e-6,
        "{m_off:?}"
    );
    let e = config(&["train.landing_loss_weight=-1"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("train.landing_loss_weight"), "{e}");
    for name in ["quick", "paper"] {
        assert!(load_preset(name).train.landing_loss_weight > 0.0, "{name}");
    }
    // The release term alone (off in every preset) also trains and is recorded.
    let rel = tmp.path().join("release");
    run(
        &d,
        &rel,
        &["train.epochs=1", "train.release_loss_weight=0.003"],
        false,
        None,
    )
    .unwrap();
    let m = mpn_train::metrics::read_metrics(&rel.join("metrics.jsonl")).unwrap();
    assert!(
        m[0].train_release_cm2.is_finite() && m[0].train_release_cm2 > 1.0,
        "{m:?}"
    );
    assert_eq!(
        (m[0].train_landing_cm2, m_on[0].train_release_cm2),
        (0.0, 0.0)
    );
    let e = config(&["train.release_loss_weight=-1"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("train.release_loss_weight"), "{e}");
}

/// `assets/configs/{name}.toml`, parsed.
fn load_preset(name: &str) -> RunConfig {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../assets/configs/{name}.toml"));
    RunConfig::from_toml(&std::fs::read_to_string(&path).unwrap(), &path, &[]).unwrap()
}

#[test]
fn the_toml_presets_use_the_encoder_presets() {
    use mpn_lang::NgramCnnConfig;
    use mpn_vision::ResidualEncoderConfig;
    for name in ["tiny", "quick", "paper"] {
        let model = load_preset(name).model;
        assert_eq!(
            model.language,
            NgramCnnConfig::preset(name).unwrap(),
            "{name}"
        );
        assert_eq!(
            model.vision,
            ResidualEncoderConfig::preset(name).unwrap(),
            "{name}"
        );
    }
}

/// The presets compare colour words by hue and chroma; a config written before that
/// setting existed (the first grounded checkpoints) keeps lightness, as it was trained.
#[test]
fn the_presets_read_colours_chromatically_and_older_configs_as_trained() {
    use mpn_lang::ColourMetric;
    use mpn_train::vocab::GroundedSpec;
    for name in ["tiny", "quick", "paper"] {
        let cfg = load_preset(name);
        assert_eq!(
            cfg.language.grounded.colour,
            ColourMetric::Chromatic,
            "{name}"
        );
    }
    let old: GroundedSpec = serde_json::from_str(r#"{"scale": 4.0}"#).unwrap();
    assert_eq!(old.colour, ColourMetric::Full);
    let e = serde_json::from_str::<GroundedSpec>(r#"{"colour": "hue"}"#)
        .unwrap_err()
        .to_string();
    assert!(e.contains("chromatic"), "{e}");
}

/// `paper-original.toml` is the paper's design: plain GloVe, no FiLM, no sentence or
/// embedding dropout, no outlier exposure, no landing term; everything else as `paper`.
#[test]
fn the_paper_original_preset_is_the_paper_preset_without_our_additions() {
    use mpn_train::vocab::Vectors;
    let (ours, paper) = (load_preset("paper"), load_preset("paper-original"));
    assert_eq!(paper.language.vectors, Vectors::Glove);
    assert_eq!(paper.model.language.embedding_dim, 50);
    assert!(!paper.model.vision.film);
    assert_eq!(
        (paper.model.sentence_dropout, paper.model.embedding_dropout),
        (0.0, 0.0)
    );
    assert_eq!(
        (
            paper.train.invalid_per_batch,
            paper.train.landing_loss_weight
        ),
        (0, 0.0)
    );
    // The rest is shared.
    assert_eq!(paper.model.hidden, ours.model.hidden);
    assert_eq!(paper.model.dmp, ours.model.dmp);
    assert_eq!(paper.model.vision.channels, ours.model.vision.channels);
    assert_eq!(paper.train.lr, ours.train.lr);
    assert_eq!(paper.train.batch_size, ours.train.batch_size);
}

/// A loaded policy's network runs on plain tensors: its outputs carry no autograd graph
/// (which would keep every intermediate of a pass alive until the output is dropped).
fn assert_inference_builds_no_graph(p: &MpnPolicy) {
    use candle_core::{DType, Device, Tensor};
    use mpn_train::model::MpnInput;
    let dev = Device::Cpu;
    let m = &p.config().model;
    let (h, w) = (m.vision.image_height, m.vision.image_width);
    let input = MpnInput {
        images: Tensor::zeros((2, 3, h, w), DType::F32, &dev).unwrap(),
        tokens: Tensor::zeros((2, m.language.sentence_len), DType::U32, &dev).unwrap(),
        start: Tensor::zeros((2, 7), DType::F32, &dev).unwrap(),
    };
    let (weights, goal) = p.model().params_t(&input, true).unwrap();
    assert!(
        !weights.track_op() && !goal.track_op(),
        "inference built a graph"
    );
}
