//! Evaluation: an oracle policy (the scripted demonstrations, [`ScriptedPolicy`]) must
//! succeed; reports are well-formed and deterministic;
//! the uncertainty AUROC behaves for noise-only and informative spreads; hostile commands
//! never panic.

use std::collections::HashSet;
use std::time::Instant;

use mpn_data::instruct::{held_out_words, TEMPLATES};
use mpn_data::seeds::episode_seed;
use mpn_data::NoProgress;
use mpn_eval::{
    evaluate, evaluate_condition, evaluate_uncertainty, goal_spread, normalize_sentence,
    rollout_gif, run_command, scenario, scene_figure, trajectory_figure, uncertainty_scenario,
    write_report, EvalCondition, EvalOptions, EvalReport, SceneMarks, ScriptedPolicy, GIF_FRAMES,
};
use mpn_eval::{Action, Observation, Policy};
use mpn_sim::{condition_holds, sample_scene, CameraConfig, Robot, SceneSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

type Key = [u64; 6];

fn key(q: &[f64; 6]) -> Key {
    q.map(f64::to_bits)
}

fn small_opts(episodes: usize) -> EvalOptions {
    EvalOptions {
        checkpoint: "oracle".into(),
        episodes,
        seed: 11,
        mc_samples: 3,
        uncertainty_scenes: Some(6),
        camera: CameraConfig {
            width: 48,
            height: 48,
            ..CameraConfig::default()
        },
        batch_size: 4,
        ..EvalOptions::default()
    }
}

fn hidden() -> NoProgress {
    NoProgress
}

fn without_timings(r: &EvalReport) -> Value {
    let mut v = serde_json::to_value(r).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("wall_s");
    o.remove("timing");
    v
}

#[test]
fn oracle_succeeds_in_every_condition_and_the_json_has_the_schema() {
    let opts = small_opts(10);
    let oracle = ScriptedPolicy::for_evaluation(&opts).unwrap();
    let report = evaluate(&oracle, &opts, &hidden()).unwrap();
    let v = serde_json::to_value(&report).unwrap();
    assert_eq!(v["checkpoint"], "oracle");
    assert_eq!(v["seed"], 11);
    assert!(v["wall_s"].as_f64().unwrap() > 0.0);
    for c in ["color", "size", "shape", "heldout_words", "six_bowls"] {
        let cr = &v["conditions"][c];
        assert_eq!(cr["episodes"], 10, "{c}");
        let rate = cr["success_rate"].as_f64().unwrap();
        let successes = cr["successes"].as_u64().unwrap();
        let lo = cr["wilson95"][0].as_f64().unwrap();
        let hi = cr["wilson95"][1].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&rate) && lo <= rate && rate <= hi && hi <= 1.0);
        assert_eq!(rate, successes as f64 / 10.0);
        assert!(rate >= 0.9, "{c}: oracle success rate {rate}: {cr}");
        let te = &cr["target_error_cm"];
        for k in ["mean", "median", "p95"] {
            let x = te[k].as_f64().unwrap();
            assert!((0.0..10.0).contains(&x), "{c} {k} = {x}");
        }
        assert!(cr["failures"].is_object());
    }
    let u = &v["uncertainty"];
    assert_eq!(u["mc_samples"], 3);
    // The oracle has no stochasticity: zero spread everywhere, AUROC exactly chance.
    assert_eq!(u["valid_goal_std_mean"], 0.0);
    assert_eq!(u["invalid_goal_std_mean"], 0.0);
    assert_eq!(u["auroc_invalid"], 0.5);
    // Per-episode records: every condition × 10, conditions in order.
    assert_eq!(report.episodes.len(), EvalCondition::ALL.len() * 10);
    // Round trip through text keeps the condition order (a `Value` map would sort it).
    let text = serde_json::to_string(&report).unwrap();
    let back: EvalReport = serde_json::from_str(&text).unwrap();
    let order = |r: &EvalReport| {
        r.conditions
            .0
            .iter()
            .map(|(c, x)| (*c, x.successes))
            .collect::<Vec<_>>()
    };
    assert_eq!(order(&back), order(&report));
    assert_eq!(
        order(&back).iter().map(|x| x.0).collect::<Vec<_>>(),
        EvalCondition::ALL
    );
    assert_eq!(back.episodes.len(), report.episodes.len());
    let keys: Vec<&str> = [
        "\"color\"",
        "\"size\"",
        "\"shape\"",
        "\"heldout_words\"",
        "\"six_bowls\"",
    ]
    .into_iter()
    .collect();
    let pos: Vec<usize> = keys.iter().map(|k| text.find(k).unwrap()).collect();
    assert!(
        pos.windows(2).all(|w| w[0] < w[1]),
        "conditions in report order"
    );

    let dir = tempfile::tempdir().unwrap();
    let files = write_report(&report, dir.path()).unwrap();
    let md = std::fs::read_to_string(&files.markdown).unwrap();
    assert!(md.contains("| heldout_words | 10 |"), "{md}");
    assert!(md.contains("AUROC"));
    for p in [
        Some(files.success),
        files.target_error,
        files.uncertainty,
        files.scenes,
    ] {
        let p = p.expect("every figure is written");
        let img = image::open(&p).unwrap();
        assert!(img.width() > 100, "{}", p.display());
    }
}

#[test]
fn same_seed_same_report_and_another_seed_other_scenes() {
    let opts = EvalOptions {
        uncertainty_scenes: Some(3),
        ..small_opts(3)
    };
    let oracle = ScriptedPolicy::for_evaluation(&opts).unwrap();
    let a = evaluate(&oracle, &opts, &hidden()).unwrap();
    let b = evaluate(&oracle, &opts, &hidden()).unwrap();
    assert_eq!(without_timings(&a), without_timings(&b));
    let other = EvalOptions { seed: 12, ..opts };
    let c = evaluate(
        &ScriptedPolicy::for_evaluation(&other).unwrap(),
        &other,
        &hidden(),
    )
    .unwrap();
    let seeds = |r: &EvalReport| r.episodes.iter().map(|e| e.scene_seed).collect::<Vec<_>>();
    assert_ne!(seeds(&a), seeds(&c));
}

#[test]
fn scenarios_follow_their_condition_and_avoid_training_seeds() {
    let robot = Robot::ur5().unwrap();
    let demo = mpn_sim::DemoConfig::default();
    let train: HashSet<u64> = (0..2000).map(|i| episode_seed(11, i)).collect();
    let held = held_out_words();
    for c in EvalCondition::ALL {
        for i in 0..6 {
            let s = scenario(c, 11, i, &demo, &robot).unwrap();
            assert!(!train.contains(&s.scene.seed));
            // The scene is reproducible from the recorded seed.
            assert_eq!(
                sample_scene(s.scene.seed, &c.scene_spec()).unwrap(),
                s.scene
            );
            let kinds = s.scene.kinds();
            match c.feature() {
                Some(f) => {
                    assert!(condition_holds(&kinds, s.scene.target, f));
                    assert_eq!(s.instruction.features.len(), 1);
                    assert!(s.instruction.features.contains(f));
                }
                None => assert!(s.instruction.features.identifies(&kinds, s.scene.target)),
            }
            if c == EvalCondition::SixBowls {
                assert_eq!(kinds.len(), 6);
            } else {
                assert!((3..=5).contains(&kinds.len()));
            }
            let uses_held_out = TEMPLATES[s.instruction.template].held_out
                || s.instruction.text.split(' ').any(|w| held.contains(w));
            assert_eq!(
                uses_held_out,
                c == EvalCondition::HeldOutWords,
                "{c}: {}",
                s.instruction.text
            );
        }
    }
    // Uncertainty scenes: the invalid command's kind is absent, the valid one names the target.
    for i in 0..6 {
        let s = uncertainty_scenario(11, i, &demo, &robot).unwrap();
        assert!(!s.scene.kinds().contains(&s.absent));
        assert!(!train.contains(&s.scene.seed));
        assert_ne!(s.valid.text, s.invalid.text);
    }
}

/// Goals: a constant plus noise that does not depend on the command's validity.
struct Noisy {
    size: (usize, usize),
}

impl Policy for Noisy {
    fn image_size(&self) -> (usize, usize) {
        self.size
    }
    fn act(&self, _obs: &[Observation<'_>]) -> mpn_eval::Result<Vec<Action>> {
        unreachable!("the uncertainty test only samples goals")
    }
    fn sample_goals(
        &self,
        obs: &[Observation<'_>],
        passes: usize,
    ) -> mpn_eval::Result<Vec<Vec<[f32; 7]>>> {
        Ok(obs
            .iter()
            .map(|o| {
                // Deterministic per observation.
                let h = o
                    .sentence
                    .bytes()
                    .fold(o.start_joints[0].to_bits(), |h, b| {
                        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
                    });
                let mut rng = ChaCha8Rng::seed_from_u64(h);
                (0..passes)
                    .map(|_| std::array::from_fn(|_| 0.3 + rng.random_range(-0.05f32..0.05)))
                    .collect()
            })
            .collect())
    }
}

/// Spread 0.01 rad for valid commands, 0.2 rad for the invalid ones it was told about.
struct Informed {
    size: (usize, usize),
    invalid: HashSet<(Key, String)>,
}

impl Policy for Informed {
    fn image_size(&self) -> (usize, usize) {
        self.size
    }
    fn act(&self, _obs: &[Observation<'_>]) -> mpn_eval::Result<Vec<Action>> {
        unreachable!("the uncertainty test only samples goals")
    }
    fn sample_goals(
        &self,
        obs: &[Observation<'_>],
        passes: usize,
    ) -> mpn_eval::Result<Vec<Vec<[f32; 7]>>> {
        Ok(obs
            .iter()
            .map(|o| {
                let bad = self
                    .invalid
                    .contains(&(key(&o.start_joints), o.sentence.to_string()));
                let s = if bad { 0.2 } else { 0.01 };
                (0..passes)
                    .map(|k| [if k % 2 == 0 { s } else { -s }; 7])
                    .collect()
            })
            .collect())
    }
}

#[test]
fn uncertainty_auroc_is_chance_for_noise_and_one_for_an_informed_spread() {
    let opts = EvalOptions {
        conditions: Vec::new(),
        mc_samples: 8,
        uncertainty_scenes: Some(60),
        batch_size: 32,
        ..small_opts(60)
    };
    let size = (48, 48);
    let u = evaluate_uncertainty(&Noisy { size }, &opts, &hidden()).unwrap();
    assert_eq!(
        (u.scenes, u.valid_goal_std.len(), u.invalid_goal_std.len()),
        (60, 60, 60)
    );
    let a = u.auroc_invalid.unwrap();
    assert!((a - 0.5).abs() < 0.15, "noise-only AUROC {a}");

    let robot = Robot::ur5().unwrap();
    let invalid = (0..60)
        .map(|i| {
            let s = uncertainty_scenario(opts.seed, i, &opts.demo, &robot).unwrap();
            (key(&s.scene.start_joints), s.invalid.text)
        })
        .collect();
    let u = evaluate_uncertainty(&Informed { size, invalid }, &opts, &hidden()).unwrap();
    assert_eq!(u.auroc_invalid, Some(1.0));
    assert!((u.valid_goal_std_mean.unwrap() - 0.01).abs() < 1e-6);
    assert!((u.invalid_goal_std_mean.unwrap() - 0.2).abs() < 1e-6);
    // A whole `evaluate` with no conditions still reports the uncertainty test.
    let r = evaluate(&Noisy { size }, &opts, &hidden()).unwrap();
    assert!(r.conditions.0.is_empty() && r.uncertainty.scenes == 60);
}

#[test]
fn goal_spread_is_the_mean_joint_std() {
    assert_eq!(goal_spread(&[[1.0; 7]; 5]), 0.0);
    let g = [[0.0; 7], [2.0; 7]];
    assert!((goal_spread(&g) - 1.0).abs() < 1e-12);
    // The gripper channel is ignored.
    let mut h = [[0.0f32; 7]; 2];
    h[1][6] = 5.0;
    assert_eq!(goal_spread(&h), 0.0);
    assert!(goal_spread(&[]).is_nan());
}

/// Returns trajectories full of NaN, or the wrong number of actions.
struct Broken {
    size: (usize, usize),
    short: bool,
}

impl Policy for Broken {
    fn image_size(&self) -> (usize, usize) {
        self.size
    }
    fn act(&self, obs: &[Observation<'_>]) -> mpn_eval::Result<Vec<Action>> {
        let n = if self.short { obs.len() - 1 } else { obs.len() };
        Ok((0..n)
            .map(|_| Action {
                trajectory: vec![[f32::NAN; 7]; 50],
                dt: 0.025,
                goal: [f32::NAN; 7],
                unknown_words: vec!["zzz".into()],
                ..Action::default()
            })
            .collect())
    }
    fn sample_goals(
        &self,
        obs: &[Observation<'_>],
        passes: usize,
    ) -> mpn_eval::Result<Vec<Vec<[f32; 7]>>> {
        Ok(vec![vec![[f32::NAN; 7]; passes]; obs.len()])
    }
}

#[test]
fn broken_policies_fail_episodes_or_error_but_never_panic() {
    let opts = small_opts(3);
    let size = (48, 48);
    let r = evaluate(&Broken { size, short: false }, &opts, &hidden()).unwrap();
    for (_, c) in &r.conditions.0 {
        assert_eq!(c.successes, 0);
        assert_eq!(c.failures.get("non_finite"), Some(&3));
        assert!(c.target_error_cm.is_none());
        assert_eq!(c.unknown_word_episodes, 3);
    }
    assert_eq!(r.uncertainty.non_finite, 12);
    assert_eq!(r.uncertainty.auroc_invalid, None);
    // The JSON still parses back (no NaN leaks into it).
    let back: EvalReport = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
    assert_eq!(back.conditions, r.conditions);
    write_report(&r, tempfile::tempdir().unwrap().path()).unwrap();

    let e = evaluate_condition(
        &Broken { size, short: true },
        &opts,
        EvalCondition::Color,
        &hidden(),
    );
    assert!(e.unwrap_err().to_string().contains("actions"));
    let e = evaluate(
        &Broken {
            size: (64, 64),
            short: false,
        },
        &opts,
        &hidden(),
    );
    assert!(e.unwrap_err().to_string().contains("48"));
    let bad = EvalOptions {
        episodes: 0,
        ..small_opts(1)
    };
    assert!(evaluate(&Broken { size, short: false }, &bad, &hidden()).is_err());
}

#[test]
fn typed_commands_run_hostile_ones_are_refused_and_figures_are_written() {
    let robot = Robot::ur5().unwrap();
    let scene = sample_scene(3, &SceneSpec::default()).unwrap();
    let demo = mpn_sim::demonstrate(&robot, &scene, &mpn_sim::DemoConfig::default()).unwrap();
    let cam = CameraConfig {
        width: 48,
        height: 48,
        ..CameraConfig::default()
    };
    let oracle = ScriptedPolicy::with_scenes((48, 48), [(scene.start_joints, demo.clone())]);
    let t = scene.target_bowl().kind;
    let sentence = format!(
        "Put the cube into the {} {} {} bowl!",
        t.size.name(),
        t.color.name(),
        t.shape.name()
    );
    let out = run_command(&oracle, &robot, &scene, &cam, &sentence, 5).unwrap();
    assert_eq!(out.intended, Some(scene.target));
    assert_eq!(out.landed_in, Some(scene.target));
    assert_eq!(out.success, Some(true));
    assert_eq!(out.goal_std, Some(0.0));
    let v = serde_json::to_value(&out).unwrap();
    for k in [
        "landed_in",
        "landing_xy",
        "goal_std",
        "bowls",
        "unknown_words",
    ] {
        assert!(v.get(k).is_some(), "{k}");
    }
    assert_eq!(v["bowls"][0]["index"], 0);
    assert!(v["bowls"][0]["size"].is_string());

    let many = "bowl ".repeat(10_000);
    for hostile in [
        "",
        "   \t\n",
        "red\u{0}bowl",
        "\u{1b}[31m red bowl",
        many.as_str(),
        "go left",
        "🥣🥣🥣",
    ] {
        let e = run_command(&oracle, &robot, &scene, &cam, hostile, 2);
        assert!(e.is_err(), "{hostile:?}");
        assert!(!e.unwrap_err().to_string().is_empty());
    }
    // Emoji and unknown words next to a bowl word are passed on, not refused.
    assert!(run_command(&oracle, &robot, &scene, &cam, "🥣 the red bowl plz", 0).is_ok());
    assert_eq!(normalize_sentence("Red,  BOWL").unwrap(), "red bowl");

    let dir = tempfile::tempdir().unwrap();
    let big = CameraConfig {
        width: 256,
        height: 256,
        ..CameraConfig::default()
    };
    let marks = SceneMarks {
        target: out.intended,
        landing: out.outcome.as_ref().map(|o| o.landing),
    };
    scene_figure(
        &dir.path().join("scene.png"),
        &scene,
        &big,
        &marks,
        std::slice::from_ref(&sentence),
    )
    .unwrap();
    trajectory_figure(
        &dir.path().join("trajectory.png"),
        &out.trajectory,
        out.dt,
        Some(out.goal),
        &sentence,
    )
    .unwrap();
    let gif = dir.path().join("rollout.gif");
    rollout_gif(
        &gif,
        &robot,
        &scene,
        &mpn_eval::figures::resized(&big, 128),
        &out.trajectory,
        out.dt,
        &marks,
        std::slice::from_ref(&sentence),
    )
    .unwrap();
    let frames = {
        use image::AnimationDecoder;
        let f = std::io::BufReader::new(std::fs::File::open(&gif).unwrap());
        image::codecs::gif::GifDecoder::new(f)
            .unwrap()
            .into_frames()
            .count()
    };
    assert_eq!(frames, GIF_FRAMES);
    for f in ["scene.png", "trajectory.png"] {
        assert!(image::open(dir.path().join(f)).unwrap().width() >= 200);
    }
}

/// `cargo test --release -p mpn-train --test it eval::oracle_throughput -- --ignored --nocapture`
#[test]
#[ignore = "timing: 1,500 episodes"]
fn oracle_throughput() {
    let opts = EvalOptions {
        checkpoint: "oracle".into(),
        episodes: 500,
        seed: 0,
        mc_samples: 0,
        camera: CameraConfig {
            width: 96,
            height: 96,
            ..CameraConfig::default()
        },
        conditions: EvalCondition::FEATURES.to_vec(),
        ..EvalOptions::default()
    };
    let t = Instant::now();
    let oracle = ScriptedPolicy::for_evaluation(&opts).unwrap();
    let table_s = t.elapsed().as_secs_f64();
    let r = evaluate(&oracle, &opts, &hidden()).unwrap();
    eprintln!(
        "1,500 episodes: {:.1} s ({:.1} episodes/s; scenes+render {:.1} s, policy {:.2} s, physics {:.1} s); oracle table {table_s:.1} s; threads {}",
        r.wall_s,
        r.timing.episodes_per_s,
        r.timing.scenes_s,
        r.timing.policy_s,
        r.timing.physics_s,
        rayon::current_num_threads()
    );
    for (c, cr) in &r.conditions.0 {
        eprintln!(
            "{c}: {}/{} {:?}; target error {:?} cm",
            cr.successes, cr.episodes, cr.failures, cr.target_error_cm
        );
        assert!(cr.success_rate >= 0.9);
    }
    assert!(r.wall_s < 180.0);
}

#[test]
fn sharded_evaluations_merge_into_the_unsharded_report() {
    let opts = small_opts(10);
    let oracle = ScriptedPolicy::for_evaluation(&opts).unwrap();
    let whole = evaluate(&oracle, &opts, &hidden()).unwrap();
    let parts: Vec<EvalReport> = [2, 0, 1]
        .iter()
        .map(|&i| {
            let o = EvalOptions {
                shard: Some((i, 3)),
                ..opts.clone()
            };
            evaluate(&oracle, &o, &hidden()).unwrap()
        })
        .collect();
    assert!(parts
        .iter()
        .all(|p| p.episodes.len() < whole.episodes.len()));
    let merged = mpn_eval::merge_reports(&parts).unwrap();
    assert_eq!(without_timings(&merged), without_timings(&whole));
    // Incomplete or mixed parts are refused.
    assert!(mpn_eval::merge_reports(&parts[..2]).is_err());
    assert!(
        mpn_eval::merge_reports(&[parts[0].clone(), parts[0].clone(), parts[1].clone()]).is_err()
    );
    assert!(mpn_eval::merge_reports(&[whole]).is_err());
}
