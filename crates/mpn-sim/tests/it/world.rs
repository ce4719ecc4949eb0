//! The steppable world: stepping a trajectory gives `execute`'s outcome bit for bit, bad
//! targets are errors that change nothing, the end of an episode, observations, rendering.

use mpn_sim::{
    demonstrate, execute, project, render, sample_scene, validate_trajectory, CameraConfig,
    DemoConfig, Failure, Phase, Robot, Scene, SceneSpec, SimError, World, CUBE_RGB,
    MAX_TRAJECTORY_STEPS,
};

use crate::golden::cases;

fn widen(row: &[f32; 7]) -> [f64; 7] {
    row.map(f64::from)
}

fn scripted(seed: u64) -> (Robot, Scene, Vec<[f32; 7]>) {
    let robot = Robot::ur5().unwrap();
    let scene = sample_scene(seed, &SceneSpec::default()).unwrap();
    let demo = demonstrate(&robot, &scene, &DemoConfig::default()).unwrap();
    (robot, scene, demo.joints)
}

#[test]
fn stepping_and_finishing_gives_the_outcome_of_execute() {
    let robot = Robot::ur5().unwrap();
    let mut stepped = 0;
    for c in cases(&robot) {
        if validate_trajectory(&robot, &c.traj, c.dt).is_err() && c.traj.len() >= 2 {
            continue; // rejected as a whole: stepping refuses the bad sample instead
        }
        let mut world = World::new(&robot, &c.scene, c.dt).unwrap();
        for row in &c.traj {
            if world.step(&widen(row)).unwrap().is_ended() {
                break;
            }
        }
        let ended = world.outcome().cloned();
        let o = world.finish();
        if let Some(e) = ended {
            assert_eq!(e, o, "{}", c.name);
        }
        assert_eq!(o, execute(&robot, &c.scene, &c.traj, c.dt), "{}", c.name);
        stepped += 1;
    }
    assert!(stepped >= 80, "{stepped}");
}

#[test]
fn a_world_can_move_to_another_thread() {
    fn send<T: Send>() {}
    send::<World>();
}

#[test]
fn bad_targets_are_errors_that_change_nothing() {
    let (robot, scene, traj) = scripted(4);
    assert!(matches!(
        World::new(&robot, &scene, 0.0),
        Err(SimError::InvalidArgument { what: "dt", .. })
    ));
    let mut world = World::new(&robot, &scene, 0.025).unwrap();
    let mut nan = widen(&traj[0]);
    nan[4] = f64::NAN;
    let mut far = widen(&traj[0]);
    far[2] = 3.3; // the elbow's limit is ±π
    for bad in [&widen(&traj[0])[..6], &[0.0; 8][..], &nan[..], &far[..]] {
        let e = world.step(bad).unwrap_err();
        assert!(
            matches!(e, SimError::InvalidArgument { what: "target", .. }),
            "{e}"
        );
    }
    assert!(world
        .step(&nan)
        .unwrap_err()
        .to_string()
        .contains("channel 4"));
    assert_eq!(world.steps(), 0);
    for row in &traj {
        if world.step(&widen(row)).unwrap().is_ended() {
            break;
        }
    }
    let steps = world.steps();
    let e = world.step(&widen(&traj[0])).unwrap_err();
    assert!(matches!(e, SimError::EpisodeOver { .. }), "{e}");
    assert_eq!(world.steps(), steps);
    assert_eq!(world.finish(), execute(&robot, &scene, &traj, 0.025));
}

#[test]
fn holding_runs_up_to_the_step_limit_then_never_released() {
    let (robot, scene, traj) = scripted(2);
    let mut world = World::new(&robot, &scene, 0.025).unwrap();
    let hold = widen(&traj[0]);
    for _ in 0..MAX_TRAJECTORY_STEPS {
        assert_eq!(world.step(&hold).unwrap(), Phase::Holding);
    }
    let e = world.step(&hold).unwrap_err();
    assert!(matches!(e, SimError::EpisodeOver { steps, .. } if steps == MAX_TRAJECTORY_STEPS));
    let o = world.finish();
    assert_eq!(o.failure, Some(Failure::NeverReleased));
    assert_eq!(o.time_to_rest, (MAX_TRAJECTORY_STEPS - 1) as f64 * 0.025);
    // Finishing before two steps is the too-short rejection, as in `execute`.
    let world = World::new(&robot, &scene, 0.025).unwrap();
    assert_eq!(
        world.finish().failure,
        Some(Failure::WrongLength { len: 0 })
    );
}

#[test]
fn observations_follow_the_episode() {
    let (robot, scene, traj) = scripted(6);
    let mut world = World::new(&robot, &scene, 0.025).unwrap();
    let q0 = robot.clamp(&scene.start_joints);
    assert_eq!(world.joints()[..6], q0);
    assert_eq!(world.joints()[6], 1.0);
    assert_eq!(world.phase(), Phase::Holding);
    assert_eq!(world.cube_pose(), robot.fk(&q0));
    let release = traj.iter().position(|r| r[6] < 0.5).unwrap();
    let mut z_release = 0.0;
    for (k, row) in traj.iter().enumerate() {
        let phase = world.step(&widen(row)).unwrap();
        assert_eq!(world.steps(), k + 1);
        assert_eq!(world.joints(), widen(row));
        if k < release {
            assert_eq!(phase, Phase::Holding);
            assert!(world.contacts().bowls.is_empty());
        } else if k == release {
            assert_eq!(phase, Phase::Released);
            z_release = world.cube_pose().translation.z;
        }
        if phase.is_ended() {
            break;
        }
    }
    assert_eq!(world.phase(), Phase::Ended);
    let outcome = world.outcome().unwrap().clone();
    assert!(outcome.success, "{outcome:?}");
    let p = world.cube_pose().translation.vector;
    assert!(p.z < z_release - 0.02, "{p:?}");
    assert!(
        (p.x - outcome.landing[0]).abs() < 1e-6 && (p.y - outcome.landing[1]).abs() < 1e-6,
        "{p:?} {outcome:?}"
    );
    let c = world.contacts();
    assert_eq!(c.bowls, [scene.target], "{c:?}");
    assert!(!c.table && !c.arm, "{c:?}");
}

/// The recorded case "drop on the table", stepped to its last sample.
fn dropped_on_the_table(robot: &Robot) -> (World, Scene) {
    let case = cases(robot)
        .into_iter()
        .find(|c| c.name == "drop on the table")
        .unwrap();
    let mut world = World::new(robot, &case.scene, case.dt).unwrap();
    for row in &case.traj {
        world.step(&widen(row)).unwrap();
    }
    (world, case.scene)
}

#[test]
fn a_drop_on_the_bare_table_touches_only_the_table() {
    let robot = Robot::ur5().unwrap();
    let (world, _) = dropped_on_the_table(&robot);
    let contacts = world.contacts().clone();
    assert_eq!(world.finish().failure, Some(Failure::MissedBowls));
    assert!(contacts.table && contacts.bowls.is_empty(), "{contacts:?}");
}

#[test]
fn stepping_past_the_trajectory_settles_as_finishing_does() {
    let (robot, scene, traj) = scripted(8);
    let release = traj.iter().position(|r| r[6] < 0.5).unwrap();
    let short = &traj[..release + 2];
    let mut world = World::new(&robot, &scene, 0.025).unwrap();
    let mut steps = 0;
    for row in short
        .iter()
        .chain(std::iter::repeat(&short[short.len() - 1]))
    {
        steps += 1;
        if world.step(&widen(row)).unwrap().is_ended() {
            break;
        }
    }
    assert!(steps < MAX_TRAJECTORY_STEPS);
    let held = world.finish();
    let finished = execute(&robot, &scene, short, 0.025);
    assert_eq!(held.landed_in, finished.landed_in);
    assert!(held.success && finished.success);
}

#[test]
fn rendering_the_state_draws_the_arm_and_the_cube() {
    let (robot, scene, _) = scripted(1);
    let cam = CameraConfig::default();
    let bare = render(&scene, &cam);
    let start = World::new(&robot, &scene, 0.025).unwrap().render(&cam);
    assert_eq!(
        start,
        World::new(&robot, &scene, 0.025).unwrap().render(&cam)
    );
    let changed = start.pixels().zip(bare.pixels()).filter(|(a, b)| a != b);
    assert!(changed.count() > 100, "the arm is drawn");

    // The cube dropped on the bare table, seen from the side below the arm.
    let (world, scene) = dropped_on_the_table(&robot);
    let p = world.cube_pose().translation.vector;
    let side = CameraConfig {
        eye: [p.x - 0.4, p.y, p.z + 0.01],
        look_at: [p.x, p.y, p.z],
        up: [0.0, 0.0, 1.0],
        ..CameraConfig::default()
    };
    let (u, v) = project(&side, [p.x, p.y, p.z]).unwrap();
    let px = world.render(&side).get_pixel(u as u32, v as u32).0;
    assert_ne!(px, render(&scene, &side).get_pixel(u as u32, v as u32).0);
    let [r, g, b] = px.map(f64::from);
    let [cr, cg, cb] = CUBE_RGB.map(f64::from);
    assert!(
        (g / r - cg / cr).abs() < 0.02 && (b / r - cb / cr).abs() < 0.02,
        "{px:?} is not the cube's colour"
    );
}
