//! Scripted demonstrations: shape of the trajectory, determinism, success in physics.

use mpn_sim::{
    demonstrate, execute, render, sample_scene, CameraConfig, Condition, DemoConfig, Failure,
    Robot, SceneSpec, RELEASE_THRESHOLD,
};
use nalgebra::Vector3;

fn success_rate(seeds: std::ops::Range<u64>) -> (usize, usize, f64) {
    let robot = Robot::ur5().unwrap();
    let cfg = DemoConfig::default();
    let specs = [
        SceneSpec::default(),
        SceneSpec::conditioned(Condition::Color),
        SceneSpec::conditioned(Condition::Size),
        SceneSpec::conditioned(Condition::Shape),
        SceneSpec::six_bowls(None),
    ];
    let (mut ok, mut n, mut max_err) = (0, 0, 0.0f64);
    for seed in seeds {
        let spec = &specs[seed as usize % specs.len()];
        let scene = sample_scene(seed, spec).unwrap();
        let demo = demonstrate(&robot, &scene, &cfg).unwrap();
        let out = execute(&robot, &scene, &demo.joints, demo.dt);
        n += 1;
        if out.success {
            ok += 1;
            max_err = max_err.max(out.target_error_cm);
        } else {
            eprintln!("seed {seed}: {out:?}");
        }
    }
    (ok, n, max_err)
}

/// 1,000 seeded scenes (a fifth each: unconditioned 3–5 bowls, colour, size, shape
/// conditions, six bowls), physics included.
#[test]
fn scripted_demos_succeed_in_1000_scenes() {
    let (ok, n, max_err) = success_rate(0..1000);
    eprintln!("demo success {ok}/{n}, max target error {max_err:.2} cm");
    assert_eq!(n, 1000);
    assert!(ok as f64 >= 0.995 * n as f64, "{ok}/{n}");
    assert!(max_err < 3.0);
}

#[test]
fn demonstration_has_the_scripted_structure() {
    let robot = Robot::ur5().unwrap();
    let cfg = DemoConfig::default();
    for seed in 0..50 {
        let scene = sample_scene(seed, &SceneSpec::default()).unwrap();
        let d = demonstrate(&robot, &scene, &cfg).unwrap();
        assert_eq!(d.joints.len(), cfg.steps);
        assert_eq!(d.dt, cfg.dt);
        // Starts at the start state, gripper closed; ends open.
        for j in 0..6 {
            assert!((d.joints[0][j] as f64 - scene.start_joints[j]).abs() < 1e-6);
        }
        assert_eq!(d.joints[0][6], 1.0);
        assert_eq!(d.joints[cfg.steps - 1][6], 0.0);
        // Gripper: monotone non-increasing ramp, crossing the threshold once.
        assert!(d.joints.windows(2).all(|w| w[1][6] <= w[0][6]));
        let release = d
            .joints
            .iter()
            .position(|r| r[6] < RELEASE_THRESHOLD)
            .unwrap();
        // At release the TCP is above the target bowl's centre, pointing down, above the rim.
        let q: [f64; 6] = std::array::from_fn(|i| d.joints[release][i] as f64);
        let p = robot.fk(&q);
        let b = scene.target_bowl();
        let t = p.translation.vector;
        assert!(
            (t.x - b.x).hypot(t.y - b.y) < 1e-3,
            "release {t:?} vs bowl {b:?}"
        );
        assert!(t.z > b.height() + 0.02 && t.z < b.height() + 0.08);
        assert!((p.rotation * Vector3::z() + Vector3::z()).norm() < 1e-3);
        // Smooth and continuous: bounded joint speed (URDF limit 3.15 rad/s), no flips.
        for w in d.joints.windows(2) {
            for (j, (a, b)) in w[0][..6].iter().zip(&w[1][..6]).enumerate() {
                let v = (b - a).abs() as f64 / d.dt;
                assert!(v < 3.15, "joint {j} speed {v}");
            }
        }
        // Retreat ends higher than release.
        let qe: [f64; 6] = std::array::from_fn(|i| d.joints[cfg.steps - 1][i] as f64);
        assert!(robot.fk(&qe).translation.z > t.z + 0.05);
    }
}

/// The `hold` demonstrator ends where it lets go: every sample from the release on is the
/// release pose (so a DMP's goal is the release pose), and it succeeds as the default does.
#[test]
fn hold_demonstrator_ends_at_the_release_pose() {
    let robot = Robot::ur5().unwrap();
    let cfg = DemoConfig::by_name("hold").unwrap();
    assert_eq!(cfg, DemoConfig::hold());
    assert_eq!(
        DemoConfig::by_name("retreat").unwrap(),
        DemoConfig::default()
    );
    let err = DemoConfig::by_name("linger").unwrap_err().to_string();
    assert!(err.contains("linger") && err.contains("hold"), "{err}");
    let (mut ok, n) = (0, 40);
    for seed in 0..n {
        let scene = sample_scene(seed, &SceneSpec::default()).unwrap();
        let d = demonstrate(&robot, &scene, &cfg).unwrap();
        let release = d
            .joints
            .iter()
            .position(|r| r[6] < RELEASE_THRESHOLD)
            .unwrap();
        // Later than the retreating demonstrator's release: the arm has arrived and stopped.
        assert!(release > cfg.steps * 3 / 4, "release at sample {release}");
        let q = |k: usize| -> [f64; 6] { std::array::from_fn(|i| d.joints[k][i] as f64) };
        let at_release = robot.fk(&q(release)).translation.vector;
        for k in release..cfg.steps {
            let p = robot.fk(&q(k)).translation.vector;
            assert!(
                (p - at_release).norm() < 1e-4,
                "sample {k} moved from the release pose"
            );
        }
        let b = scene.target_bowl();
        assert!((at_release.x - b.x).hypot(at_release.y - b.y) < 1e-3);
        assert_eq!(d.joints[cfg.steps - 1][6], 0.0);
        ok += usize::from(execute(&robot, &scene, &d.joints, d.dt).success);
    }
    assert!(ok >= n as usize - 1, "{ok}/{n}");
}

#[test]
fn demonstration_length_and_dt_are_configurable() {
    let robot = Robot::ur5().unwrap();
    let scene = sample_scene(1, &SceneSpec::default()).unwrap();
    let cfg = DemoConfig {
        steps: 120,
        dt: 0.04,
        ..DemoConfig::default()
    };
    let d = demonstrate(&robot, &scene, &cfg).unwrap();
    assert_eq!(d.joints.len(), 120);
    let out = execute(&robot, &scene, &d.joints, d.dt);
    assert!(out.success, "{out:?}");
    let bad = DemoConfig {
        steps: 3,
        ..DemoConfig::default()
    };
    assert!(demonstrate(&robot, &scene, &bad).is_err());
}

#[test]
fn same_seed_same_trajectory_outcome_and_image() {
    let robot = Robot::ur5().unwrap();
    let cfg = DemoConfig::default();
    let run = |seed| {
        let scene = sample_scene(seed, &SceneSpec::conditioned(Condition::Color)).unwrap();
        let d = demonstrate(&robot, &scene, &cfg).unwrap();
        let o = execute(&robot, &scene, &d.joints, d.dt);
        let img = render(&scene, &CameraConfig::default());
        (scene, d, o, img.into_raw())
    };
    let a = run(9);
    let b = run(9);
    assert_eq!(a.0, b.0);
    assert_eq!(a.1, b.1);
    assert_eq!(a.2, b.2);
    assert_eq!(a.3, b.3);
    let c = run(10);
    assert_ne!(a.1, c.1);
    assert_ne!(a.3, c.3);
}

#[test]
fn a_demo_for_another_bowl_lands_there_and_fails_with_wrong_bowl() {
    let robot = Robot::ur5().unwrap();
    let scene = sample_scene(5, &SceneSpec::default()).unwrap();
    let mut other = scene.clone();
    other.target = (scene.target + 1) % scene.bowls.len();
    let d = demonstrate(&robot, &other, &DemoConfig::default()).unwrap();
    let out = execute(&robot, &scene, &d.joints, d.dt);
    assert!(!out.success);
    assert_eq!(out.landed_in, Some(other.target));
    assert_eq!(
        out.failure,
        Some(Failure::WrongBowl {
            landed_in: other.target
        })
    );
    let b = scene.target_bowl();
    let want = 100.0 * (out.landing[0] - b.x).hypot(out.landing[1] - b.y);
    assert!((out.target_error_cm - want).abs() < 1e-9 && want > 10.0);
}
