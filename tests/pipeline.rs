//! Cross-crate pipeline tests on a tiny dataset: generate → train → checkpoint → reload.

use std::path::Path;

use mpn_data::{generate, DataPreset, GenOptions, NoProgress};
use mpn_eval::{evaluate, EvalOptions, Observation, Policy};
use mpn_sim::{render, sample_scene, to_hwc, SceneSpec};
use mpn_train::data::load_training_data;
use mpn_train::MpnPolicy;
use mpn_train::{train, RunConfig, TrainOptions};

fn tiny_dataset(dir: &Path) {
    let preset = DataPreset::tiny().with_episodes(24, Some(8)).unwrap();
    let opts = GenOptions {
        config: preset.config(3),
        shard: None,
        force: false,
    };
    generate(dir, &opts, &NoProgress).unwrap();
}

fn tiny_config(epochs: usize) -> RunConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/configs/tiny.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    RunConfig::from_toml(&text, &path, &[format!("train.epochs={epochs}")]).unwrap()
}

fn train_run(data: &Path, out: &Path, epochs: usize) -> (Vec<f64>, mpn_train::TrainSummary) {
    let loaded = load_training_data(data, &tiny_config(epochs).language).unwrap();
    let mut cfg = tiny_config(epochs);
    cfg.camera = loaded.camera.clone();
    cfg.language.fingerprint = Some(loaded.fingerprint.clone());
    let mut losses = Vec::new();
    let mut record = |_step: u64, loss: f64| losses.push(loss);
    let summary = train(
        &cfg,
        &loaded.train,
        &loaded.validation,
        Some(loaded.data_ref.clone()),
        TrainOptions {
            out,
            resume: false,
            embeddings: loaded.embeddings.clone(),
            progress: &NoProgress,
            on_step: Some(&mut record),
            max_epochs_now: None,
        },
    )
    .unwrap();
    (losses, summary)
}

fn observe(policy: &MpnPolicy, seeds: &[u64]) -> Vec<Vec<[f32; 7]>> {
    let cam = policy.camera();
    let scenes: Vec<_> = seeds
        .iter()
        .map(|&s| sample_scene(s, &SceneSpec::default()).unwrap())
        .collect();
    let images: Vec<Vec<u8>> = scenes.iter().map(|s| to_hwc(&render(s, &cam))).collect();
    let obs: Vec<Observation<'_>> = scenes
        .iter()
        .zip(&images)
        .map(|(s, img)| Observation {
            image: img,
            sentence: "drop the cube into the red bowl",
            start_joints: s.start_joints,
        })
        .collect();
    policy
        .act(&obs)
        .unwrap()
        .into_iter()
        .map(|a| a.trajectory)
        .collect()
}

#[test]
fn tiny_pipeline_trains_checkpoints_and_reloads_identically() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    tiny_dataset(&data);

    let run_a = tmp.path().join("run-a");
    let (losses_a, summary) = train_run(&data, &run_a, 2);
    assert_eq!(summary.epochs, 2);
    assert!(summary.steps > 0 && losses_a.iter().all(|l| l.is_finite()));
    for f in [
        "config.json",
        "model.safetensors",
        "optimizer.safetensors",
        "state.json",
        "metrics.jsonl",
        "best/model.safetensors",
        "loss.png",
    ] {
        assert!(run_a.join(f).is_file(), "missing {f}");
    }

    // Reload: the checkpoint acts identically every time it is loaded.
    let p1 = MpnPolicy::load(&run_a).unwrap();
    let p2 = MpnPolicy::load(&run_a).unwrap();
    let (o1, o2) = (observe(&p1, &[1, 2, 3]), observe(&p2, &[1, 2, 3]));
    assert_eq!(o1, o2);
    assert_eq!(o1[0].len(), p1.config().model.dmp.steps);
    assert!(o1.iter().flatten().flatten().all(|v| v.is_finite()));

    // Evaluation end to end on a few episodes: the JSON has the contract's keys and ranges.
    let opts = EvalOptions {
        checkpoint: run_a.display().to_string(),
        episodes: 3,
        mc_samples: 4,
        uncertainty_scenes: Some(3),
        camera: p1.camera(),
        keep_episodes: false,
        ..EvalOptions::default()
    };
    let report = evaluate(&p1, &opts, &NoProgress).unwrap();
    let json = serde_json::to_value(&report).unwrap();
    for key in ["checkpoint", "seed", "conditions", "uncertainty", "wall_s"] {
        assert!(json.get(key).is_some(), "missing key {key}");
    }
    for c in ["color", "size", "shape", "heldout_words", "six_bowls"] {
        let v = &json["conditions"][c];
        assert_eq!(v["episodes"], 3, "{c}");
        let rate = v["success_rate"].as_f64().unwrap();
        let (lo, hi) = (
            v["wilson95"][0].as_f64().unwrap(),
            v["wilson95"][1].as_f64().unwrap(),
        );
        assert!(
            (0.0..=1.0).contains(&rate) && lo <= rate && rate <= hi && hi <= 1.0,
            "{c}: {v}"
        );
        assert!(v["successes"].as_u64().unwrap() <= 3);
        assert!(v.get("target_error_cm").is_some());
    }
    let u = &json["uncertainty"];
    assert_eq!(u["mc_samples"], 4);
    for k in [
        "valid_goal_std_mean",
        "invalid_goal_std_mean",
        "auroc_invalid",
    ] {
        assert!(u.get(k).is_some(), "missing uncertainty.{k}");
    }
    if let Some(a) = u["auroc_invalid"].as_f64() {
        assert!((0.0..=1.0).contains(&a));
    }

    // Determinism: the same seed and thread count give the same losses and weights.
    let run_b = tmp.path().join("run-b");
    let (losses_b, _) = train_run(&data, &run_b, 2);
    assert_eq!(losses_a, losses_b);
    assert_eq!(
        std::fs::read(run_a.join("model.safetensors")).unwrap(),
        std::fs::read(run_b.join("model.safetensors")).unwrap()
    );
}
