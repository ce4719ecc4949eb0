//! Execution of bad and hostile trajectories: clean failures, never a panic.

use mpn_sim::{
    demonstrate, execute, execute_flat, sample_scene, DemoConfig, Failure, Outcome, Robot, Scene,
    SceneSpec, MAX_TRAJECTORY_STEPS,
};
use proptest::prelude::*;

fn setup() -> (Robot, Scene) {
    (
        Robot::ur5().unwrap(),
        sample_scene(17, &SceneSpec::default()).unwrap(),
    )
}

fn well_formed(o: &Outcome) {
    assert_eq!(o.success, o.failure.is_none(), "{o:?}");
    assert!(o.landing.iter().all(|v| v.is_finite()), "{o:?}");
    assert!(
        o.target_error_cm.is_finite() && o.target_error_cm >= 0.0,
        "{o:?}"
    );
    assert!(o.time_to_rest.is_finite() && o.time_to_rest >= 0.0, "{o:?}");
    if o.success {
        assert!(o.landed_in.is_some());
    }
}

fn hold(q: [f64; 6], g: f32, n: usize) -> Vec<[f32; 7]> {
    let row: [f32; 7] = std::array::from_fn(|i| if i < 6 { q[i] as f32 } else { g });
    vec![row; n]
}

#[test]
fn rejections_name_the_reason() {
    let (r, s) = setup();
    let good = demonstrate(&r, &s, &DemoConfig::default()).unwrap().joints;
    let o = execute(&r, &s, &[], 0.025);
    assert_eq!(o.failure, Some(Failure::WrongLength { len: 0 }));
    let o = execute(&r, &s, &good[..1], 0.025);
    assert_eq!(o.failure, Some(Failure::WrongLength { len: 1 }));
    let long = vec![good[0]; MAX_TRAJECTORY_STEPS + 1];
    assert!(matches!(
        execute(&r, &s, &long, 0.025).failure,
        Some(Failure::WrongLength { .. })
    ));
    for dt in [0.0, -0.1, f64::NAN, f64::INFINITY, 10.0] {
        let o = execute(&r, &s, &good, dt);
        assert!(
            matches!(o.failure, Some(Failure::InvalidDt { .. })),
            "{dt}: {o:?}"
        );
    }
    let mut nan = good.clone();
    nan[57][3] = f32::NAN;
    assert_eq!(
        execute(&r, &s, &nan, 0.025).failure,
        Some(Failure::NonFinite {
            step: 57,
            channel: 3
        })
    );
    let mut inf = good.clone();
    inf[3][6] = f32::NEG_INFINITY;
    assert_eq!(
        execute(&r, &s, &inf, 0.025).failure,
        Some(Failure::NonFinite {
            step: 3,
            channel: 6
        })
    );
    let mut lim = good.clone();
    lim[10][2] = 3.3; // elbow limit is ±π
    assert!(matches!(
        execute(&r, &s, &lim, 0.025).failure,
        Some(Failure::JointLimitExceeded {
            step: 10,
            joint: 2,
            ..
        })
    ));
    let flat: Vec<f32> = good.iter().flat_map(|r| r[..6].to_vec()).collect();
    assert_eq!(
        execute_flat(&r, &s, &flat, 6, 0.025).failure,
        Some(Failure::WrongChannels { channels: 6 })
    );
    let flat7: Vec<f32> = good.iter().flatten().copied().collect();
    assert_eq!(
        execute_flat(&r, &s, &flat7, 7, 0.025),
        execute(&r, &s, &good, 0.025)
    );
    for o in [execute(&r, &s, &nan, 0.025), execute(&r, &s, &[], 0.025)] {
        well_formed(&o);
        assert_eq!(o.landed_in, None);
    }
}

#[test]
fn never_released_missed_and_thrown() {
    let (r, s) = setup();
    let closed = hold(s.start_joints, 1.0, 50);
    let o = execute(&r, &s, &closed, 0.025);
    assert_eq!(o.failure, Some(Failure::NeverReleased));
    well_formed(&o);

    // Open at the start pose: the start TCP is near (0.45, 0, 0.33) ± noise; the cube
    // lands wherever physics puts it; the outcome must be consistent with the landing.
    let o = execute(&r, &s, &hold(s.start_joints, 0.0, 50), 0.025);
    well_formed(&o);
    assert_eq!(o.landed_in, s.bowl_containing(o.landing));

    // Swing the shoulder fast and open mid-swing: the cube is thrown off the table.
    let n = 40;
    let traj: Vec<[f32; 7]> = (0..n)
        .map(|k| {
            let mut q = s.start_joints;
            q[0] += 3.0 * k as f64 / n as f64;
            q[1] += 0.8 * k as f64 / n as f64;
            let g = if k < 20 { 1.0 } else { 0.0 };
            std::array::from_fn(|i| if i < 6 { q[i] as f32 } else { g })
        })
        .collect();
    let o = execute(&r, &s, &traj, 0.01);
    well_formed(&o);
    assert_eq!(o.failure, Some(Failure::FellOffTable), "{o:?}");
}

#[test]
fn releasing_over_bare_table_misses() {
    let (r, s) = setup();
    // Find a spot on the table far from every bowl, above it, and drop there.
    let spot = [
        (0.3, 0.0),
        (0.3, 0.3),
        (0.3, -0.3),
        (0.65, 0.3),
        (0.65, -0.3),
        (0.2, 0.15),
        (0.2, -0.15),
    ]
    .into_iter()
    .find(|&(x, y)| s.bowls.iter().all(|b| (b.x - x).hypot(b.y - y) > 0.2))
    .expect("no free spot");
    let target = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(spot.0, spot.1, 0.12),
        mpn_sim::tool_down(mpn_sim::grasp_yaw(spot.0, spot.1)),
    );
    let q = r.ik(&target, &s.start_joints).unwrap();
    let mut traj = hold(q, 1.0, 10);
    traj.extend(hold(q, 0.0, 10));
    let o = execute(&r, &s, &traj, 0.025);
    well_formed(&o);
    assert_eq!(o.failure, Some(Failure::MissedBowls), "{o:?}");
    assert!((o.landing[0] - spot.0).hypot(o.landing[1] - spot.1) < 0.03);
    assert!(
        (o.landing[2] - 0.02).abs() < 0.005,
        "cube centre rests 2 cm above the table"
    );
}

fn any_value() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -7.0f32..7.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => any::<f32>(),
    ]
}

fn any_dt() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => 0.001f64..0.2,
        1 => Just(0.0),
        1 => Just(-0.025),
        1 => Just(f64::NAN),
        1 => Just(1e12),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn arbitrary_trajectories_never_panic(
        traj in prop::collection::vec(prop::array::uniform7(any_value()), 0..40),
        dt in any_dt(),
    ) {
        let (r, s) = setup();
        let o = execute(&r, &s, &traj, dt);
        well_formed(&o);
    }

    /// Valid but wild trajectories (anywhere within the limits, any gripper value) run
    /// through physics and end with a well-formed outcome.
    #[test]
    fn wild_valid_trajectories_run_cleanly(
        traj in prop::collection::vec(
            (prop::array::uniform6(-1.0f64..1.0), -0.5f32..1.5),
            2..30,
        ),
        dt in 0.002f64..0.1,
    ) {
        let (r, s) = setup();
        let lim = r.joint_limits();
        let rows: Vec<[f32; 7]> = traj
            .iter()
            .map(|(u, g)| std::array::from_fn(|i| {
                if i < 6 { (u[i] * lim[i].1 * 0.999) as f32 } else { *g }
            }))
            .collect();
        let o = execute(&r, &s, &rows, dt);
        well_formed(&o);
        prop_assert!(o.failure != Some(Failure::PhysicsDiverged));
    }
}
