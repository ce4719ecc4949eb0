//! Regression test of the shipped checkpoint (`assets/checkpoints/mpn`): evaluating a small
//! fixed set of scenarios gives the success rates recorded when it was committed
//! (`expected.json` beside it). Evaluation is deterministic, so the tolerance only absorbs
//! float differences across machines: at most one episode per condition may flip. The
//! MC-dropout uncertainty test on a few scenes is recorded too: its AUROC may move by at
//! most `AUROC_TOLERANCE` (seeded dropout masks make it deterministic on one machine).
//!
//! Re-record after replacing the checkpoint: `MPN_BLESS=1 cargo test -p mpn-tests --test checkpoint`.

use std::path::Path;

use mpn_data::NoProgress;
use mpn_eval::{evaluate, EvalCondition, EvalOptions, Policy};
use mpn_train::MpnPolicy;

const EPISODES: usize = 12;
const UNCERTAINTY_SCENES: usize = 12;
const MC_SAMPLES: usize = 10;
const AUROC_TOLERANCE: f64 = 0.1;

#[test]
fn shipped_checkpoint_reproduces_its_recorded_success_rates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/checkpoints/mpn");
    let policy = MpnPolicy::load(&dir).expect("the shipped checkpoint loads");
    assert_eq!(
        policy.image_size(),
        (
            policy.camera().height as usize,
            policy.camera().width as usize
        )
    );
    let opts = EvalOptions {
        checkpoint: "assets/checkpoints/mpn".into(),
        episodes: EPISODES,
        seed: 12345,
        mc_samples: MC_SAMPLES,
        uncertainty_scenes: Some(UNCERTAINTY_SCENES),
        camera: policy.camera(),
        conditions: vec![
            EvalCondition::Color,
            EvalCondition::Size,
            EvalCondition::Shape,
        ],
        keep_episodes: false,
        ..EvalOptions::default()
    };
    let report = evaluate(&policy, &opts, &NoProgress).unwrap();
    let got: serde_json::Value = serde_json::to_value(&report).unwrap();
    let rates: serde_json::Map<String, serde_json::Value> = ["color", "size", "shape"]
        .iter()
        .map(|c| (c.to_string(), got["conditions"][c]["success_rate"].clone()))
        .collect();
    let expected_path = dir.join("expected.json");
    let auroc = got["uncertainty"]["auroc_invalid"].as_f64();
    let auroc = auroc.expect("the uncertainty test ran and gave an AUROC");
    if std::env::var_os("MPN_BLESS").is_some() {
        let text = serde_json::to_string_pretty(&serde_json::json!({
            "seed": opts.seed, "episodes": EPISODES, "success_rate": rates,
            "uncertainty_scenes": UNCERTAINTY_SCENES, "mc_samples": MC_SAMPLES,
            "auroc_invalid": auroc,
        }))
        .unwrap();
        std::fs::write(&expected_path, text + "\n").unwrap();
        return;
    }
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&expected_path).expect("expected.json"))
            .unwrap();
    for c in ["color", "size", "shape"] {
        let (e, g) = (
            expected["success_rate"][c].as_f64().unwrap(),
            rates[c].as_f64().unwrap(),
        );
        assert!(
            (e - g).abs() <= 1.0 / EPISODES as f64 + 1e-9,
            "{c}: success rate {g} vs recorded {e}"
        );
    }
    let e = expected["auroc_invalid"]
        .as_f64()
        .expect("expected.json records auroc_invalid");
    assert!(
        (e - auroc).abs() <= AUROC_TOLERANCE,
        "auroc_invalid {auroc} vs recorded {e}"
    );
}

/// An observation's MC-dropout masks depend on it alone: not on the other observations of
/// the call, nor on its position among them. (The samples agree to float rounding: matrix
/// products of different batch sizes round differently in the last bits.)
#[test]
fn mc_samples_do_not_depend_on_the_batch() {
    use mpn_eval::Observation;
    use mpn_sim::{render, sample_scene, SceneSpec};
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/checkpoints/mpn");
    let policy = MpnPolicy::load(&dir).unwrap();
    let cam = policy.camera();
    let scenes: Vec<_> = (0..3u64)
        .map(|s| sample_scene(s, &SceneSpec::default()).unwrap())
        .collect();
    let images: Vec<Vec<u8>> = scenes.iter().map(|s| render(s, &cam).into_raw()).collect();
    let obs: Vec<Observation<'_>> = scenes
        .iter()
        .zip(&images)
        .map(|(s, i)| Observation {
            image: i,
            sentence: "put the cube in the red bowl",
            start_joints: s.start_joints,
        })
        .collect();
    let all = policy.sample_goals(&obs, 7).unwrap();
    let last = policy.sample_goals(&obs[2..], 7).unwrap();
    let reversed = policy
        .sample_goals(&[obs[2].clone(), obs[0].clone()], 7)
        .unwrap();
    let close = |a: &[[f32; 7]], b: &[[f32; 7]]| {
        a.iter()
            .flatten()
            .zip(b.iter().flatten())
            .all(|(x, y)| (x - y).abs() <= 1e-5 * x.abs().max(1.0))
    };
    assert!(close(&all[2], &last[0]));
    assert!(close(&all[2], &reversed[0]));
    assert!(close(&all[0], &reversed[1]));
    assert_ne!(all[0][0], all[0][1], "passes differ");
}
