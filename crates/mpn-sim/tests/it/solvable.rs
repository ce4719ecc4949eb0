//! The shared scene-plus-demonstration retry loop: seeds in attempt order, which errors
//! resample and which abort, exhaustion.

use std::cell::RefCell;

use mpn_sim::{
    demonstrate, first_solvable_scene, sample_invalid_scene, sample_scene, DemoConfig, Robot,
    SceneSpec, SimError, MAX_SCENE_ATTEMPTS,
};

/// An approach waypoint so high that the demonstrator rejects scenes 0–2 (a wrist flip)
/// and solves scene 3.
fn picky() -> DemoConfig {
    DemoConfig {
        approach_height: 0.47,
        ..DemoConfig::default()
    }
}

fn sampling_error(seed: u64) -> SimError {
    SimError::SceneSampling {
        seed,
        attempts: 1,
        reason: "forced".into(),
    }
}

#[test]
fn keeps_the_first_demonstrable_scene_in_attempt_order() {
    let robot = Robot::ur5().unwrap();
    let spec = SceneSpec::default();
    let cfg = picky();
    let seeds = RefCell::new(Vec::new());
    let got = first_solvable_scene(
        &robot,
        &cfg,
        |k| 1000 + k as u64,
        |s| {
            seeds.borrow_mut().push(s);
            Ok((sample_scene(s - 1000, &spec)?, ()))
        },
    )
    .unwrap();
    assert_eq!(got.resampled, 3);
    assert_eq!(*seeds.borrow(), [1000, 1001, 1002, 1003]);
    // The rejected ones were rejected by the demonstrator, with a resample error.
    for s in 0..3 {
        let e = demonstrate(&robot, &sample_scene(s, &spec).unwrap(), &cfg).unwrap_err();
        assert!(e.is_resample(), "{e}");
        assert!(matches!(e, SimError::Discontinuous { .. }), "{e}");
    }
    let scene = sample_scene(3, &spec).unwrap();
    assert_eq!(got.scene, scene);
    assert_eq!(got.demo, demonstrate(&robot, &scene, &cfg).unwrap());
}

#[test]
fn sampling_failures_resample_and_the_extra_value_comes_back() {
    let robot = Robot::ur5().unwrap();
    let spec = SceneSpec::default();
    let seeds = RefCell::new(Vec::new());
    let got = first_solvable_scene(
        &robot,
        &DemoConfig::default(),
        |k| 7 * k as u64,
        |s| {
            seeds.borrow_mut().push(s);
            if s < 14 {
                return Err(sampling_error(s));
            }
            sample_invalid_scene(s, &spec)
        },
    )
    .unwrap();
    assert_eq!(*seeds.borrow(), [0, 7, 14]);
    assert_eq!(got.resampled, 2);
    let (scene, absent) = sample_invalid_scene(14, &spec).unwrap();
    assert_eq!((got.scene, got.extra), (scene, absent));
}

#[test]
fn other_errors_abort_at_once() {
    let robot = Robot::ur5().unwrap();
    let calls = RefCell::new(0);
    let bad_spec = SceneSpec {
        bowls: 0..=0,
        condition: None,
    };
    let e = first_solvable_scene(
        &robot,
        &DemoConfig::default(),
        |k| k as u64,
        |s| {
            *calls.borrow_mut() += 1;
            Ok((sample_scene(s, &bad_spec)?, ()))
        },
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            SimError::InvalidArgument {
                what: "spec.bowls",
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(*calls.borrow(), 1);
    // A demonstrator error that is not about the scene aborts too.
    let short = DemoConfig {
        steps: 3,
        ..DemoConfig::default()
    };
    let e = first_solvable_scene(
        &robot,
        &short,
        |k| k as u64,
        |s| Ok((sample_scene(s, &SceneSpec::default())?, ())),
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            SimError::InvalidArgument {
                what: "cfg.steps",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn exhaustion_reports_the_attempts_and_the_last_rejection() {
    let robot = Robot::ur5().unwrap();
    let seeds = RefCell::new(Vec::new());
    let e = first_solvable_scene::<()>(
        &robot,
        &DemoConfig::default(),
        |k| 100 + k as u64,
        |s| {
            seeds.borrow_mut().push(s);
            Err(sampling_error(s))
        },
    )
    .unwrap_err();
    let want: Vec<u64> = (100..100 + MAX_SCENE_ATTEMPTS as u64).collect();
    assert_eq!(*seeds.borrow(), want);
    match &e {
        SimError::NoSolvableScene { attempts, last } => {
            assert_eq!(*attempts, MAX_SCENE_ATTEMPTS);
            assert!(matches!(**last, SimError::SceneSampling { seed: 163, .. }));
        }
        other => panic!("{other}"),
    }
    assert!(!e.is_resample());
    assert_eq!(
        e.to_string(),
        format!(
            "no solvable scene in 64 attempts (last error: {})",
            sampling_error(163)
        )
    );
}

#[test]
fn only_scene_errors_resample() {
    let yes = [
        sampling_error(1),
        SimError::IkFailed {
            context: String::new(),
            position_error_m: 1.0,
            orientation_error_rad: 1.0,
        },
        SimError::Discontinuous {
            waypoint: "approach".into(),
            joint: 0,
            jump_rad: 3.0,
        },
    ];
    assert!(yes.iter().all(SimError::is_resample));
    let no = SimError::InvalidArgument {
        what: "x",
        message: String::new(),
    };
    assert!(!no.is_resample());
}
