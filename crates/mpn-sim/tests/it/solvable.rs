//! The shared scene-plus-demonstration retry loop: seeds in attempt order, which errors
//! resample and which abort, exhaustion.

use std::cell::RefCell;

use mpn_sim::{
    demonstrate, first_solvable_scene, sample_invalid_scene, sample_scene, DemoConfig,
    Demonstration, Robot, Scene, SceneSpec, SimError, SolvedScene, MAX_SCENE_ATTEMPTS,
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

/// Which errors the replaced loops in mpn-train resampled on.
#[derive(Clone, Copy)]
enum OldRule {
    /// `generate_episode`: scene sampling errors from the sampler, IK and discontinuity
    /// errors from the demonstrator.
    PerStage,
    /// `scenario` and `uncertainty_scenario`: any of the three from either.
    Union,
}

/// The loop as mpn-train wrote it (before `first_solvable_scene`): `Ok` is what it kept
/// plus the attempt index, `Err` the aborting error or, on exhaustion, the last rejection.
#[allow(clippy::type_complexity)]
fn old_loop<T>(
    rule: OldRule,
    robot: &Robot,
    demo: &DemoConfig,
    seed: impl Fn(u32) -> u64,
    mut sample: impl FnMut(u64) -> Result<(Scene, T), SimError>,
) -> Result<(Scene, T, Demonstration, u32), (bool, String)> {
    let from_sampler = |e: &SimError| match rule {
        OldRule::PerStage => matches!(e, SimError::SceneSampling { .. }),
        OldRule::Union => e.is_resample(),
    };
    let from_demo = |e: &SimError| match rule {
        OldRule::PerStage => {
            matches!(
                e,
                SimError::IkFailed { .. } | SimError::Discontinuous { .. }
            )
        }
        OldRule::Union => e.is_resample(),
    };
    let mut last = None;
    for attempt in 0..64 {
        let (scene, extra) = match sample(seed(attempt)) {
            Ok(x) => x,
            Err(e) if from_sampler(&e) => {
                last = Some(e);
                continue;
            }
            Err(e) => return Err((false, e.to_string())),
        };
        match demonstrate(robot, &scene, demo) {
            Ok(d) => return Ok((scene, extra, d, attempt)),
            Err(e) if from_demo(&e) => last = Some(e),
            Err(e) => return Err((false, e.to_string())),
        }
    }
    Err((true, last.map(|e| e.to_string()).unwrap_or_default()))
}

fn same<T: PartialEq + std::fmt::Debug>(
    new: Result<SolvedScene<T>, SimError>,
    old: Result<(Scene, T, Demonstration, u32), (bool, String)>,
) -> u32 {
    match (new, old) {
        (Ok(n), Ok((scene, extra, demo, attempt))) => {
            assert_eq!(
                (n.scene, n.extra, n.demo, n.resampled),
                (scene, extra, demo, attempt)
            );
            attempt
        }
        (Err(SimError::NoSolvableScene { attempts, last }), Err((true, old_last))) => {
            assert_eq!((attempts, last.to_string()), (64, old_last));
            64
        }
        (Err(e), Err((false, old))) => {
            assert_eq!(e.to_string(), old);
            0
        }
        (new, old) => panic!("{new:?} vs {old:?}"),
    }
}

/// The one loop reproduces the three it replaces: same scene, extra value, demonstration
/// and attempt count, and on exhaustion the same last error (so the callers' messages are
/// byte-identical), with configurations that reject few, many and all attempts.
#[test]
fn reproduces_the_three_loops_it_replaces() {
    let robot = Robot::ur5().unwrap();
    let spec = SceneSpec::default();
    let (mut resampled, mut exhausted) = (0, 0);
    for approach_height in [0.2, 0.47, 0.5] {
        let cfg = DemoConfig {
            approach_height,
            ..DemoConfig::default()
        };
        for index in 0..6u64 {
            let seed = |k: u32| index * 1_000 + k as u64 * 7;
            let plain = |s| Ok((sample_scene(s, &spec)?, ()));
            for rule in [OldRule::PerStage, OldRule::Union] {
                let new = first_solvable_scene(&robot, &cfg, seed, plain);
                let n = same(new, old_loop(rule, &robot, &cfg, seed, plain));
                resampled += n;
                exhausted += usize::from(n == 64);
            }
            let invalid = |s| sample_invalid_scene(s, &spec);
            let new = first_solvable_scene(&robot, &cfg, seed, invalid);
            same(new, old_loop(OldRule::Union, &robot, &cfg, seed, invalid));
        }
    }
    assert!(resampled > 64 && exhausted > 0, "{resampled} {exhausted}");
}
