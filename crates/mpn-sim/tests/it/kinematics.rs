//! FK against the DH table, IK on random reachable targets, URDF errors.

use mpn_sim::{tool_down, Robot, HOME_JOINTS};
use nalgebra::{Isometry3, Matrix4, Translation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Published UR5 standard-DH table: (d, a, alpha).
const DH: [(f64, f64, f64); 6] = [
    (0.089159, 0.0, std::f64::consts::FRAC_PI_2),
    (0.0, -0.425, 0.0),
    (0.0, -0.39225, 0.0),
    (0.10915, 0.0, std::f64::consts::FRAC_PI_2),
    (0.09465, 0.0, -std::f64::consts::FRAC_PI_2),
    (0.0823, 0.0, 0.0),
];
const TCP_BEYOND_FLANGE: f64 = 0.065;

/// Independent DH forward kinematics with 4×4 matrices, plus the base yaw of π (ROS base
/// convention) and the TCP offset along the flange z axis.
fn dh_fk(q: &[f64; 6]) -> Matrix4<f64> {
    let mut t = Matrix4::new(
        -1.0, 0.0, 0.0, 0.0, //
        0.0, -1.0, 0.0, 0.0, //
        0.0, 0.0, 1.0, 0.0, //
        0.0, 0.0, 0.0, 1.0,
    );
    for (i, &(d, a, al)) in DH.iter().enumerate() {
        let (ct, st, ca, sa) = (q[i].cos(), q[i].sin(), al.cos(), al.sin());
        t *= Matrix4::new(
            ct,
            -st * ca,
            st * sa,
            a * ct, //
            st,
            ct * ca,
            -ct * sa,
            a * st, //
            0.0,
            sa,
            ca,
            d, //
            0.0,
            0.0,
            0.0,
            1.0,
        );
    }
    let mut tool = Matrix4::identity();
    tool[(2, 3)] = TCP_BEYOND_FLANGE;
    t * tool
}

#[test]
fn fk_zero_pose_matches_hand_derived_value() {
    let r = Robot::ur5().unwrap();
    let p = r.fk(&[0.0; 6]);
    // At q = 0 the arm is stretched along +x (after the base yaw of π):
    // x = -(a2 + a3), y = d4 + d6 + tcp (tool axis along +y), z = d1 - d5.
    let want = Vector3::new(
        0.425 + 0.39225,
        0.10915 + 0.0823 + 0.065,
        0.089159 - 0.09465,
    );
    assert!(
        (p.translation.vector - want).norm() < 1e-9,
        "{:?}",
        p.translation
    );
    // Tool z axis along +y.
    assert!((p.rotation * Vector3::z() - Vector3::y()).norm() < 1e-9);
}

#[test]
fn fk_matches_dh_table_at_random_configurations() {
    let r = Robot::ur5().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..500 {
        let q: [f64; 6] = std::array::from_fn(|_| rng.random_range(-6.2..6.2));
        let m = r.fk(&q).to_homogeneous();
        let d = dh_fk(&q);
        assert!((m - d).amax() < 1e-9, "q = {q:?}\n{m}\n{d}");
    }
}

#[test]
fn home_pose_points_the_tool_down_above_the_region() {
    let r = Robot::ur5().unwrap();
    let p = r.fk(&HOME_JOINTS);
    assert!((p.rotation * Vector3::z() + Vector3::z()).norm() < 2e-3);
    let t = p.translation.vector;
    assert!(
        (t.x - 0.45).abs() < 0.01 && t.y.abs() < 0.01 && (t.z - 0.33).abs() < 0.01,
        "{t:?}"
    );
}

/// Random joint configurations whose TCP lies in the workspace above the table.
fn random_reachable(rng: &mut ChaCha8Rng, r: &Robot) -> ([f64; 6], Isometry3<f64>) {
    loop {
        let q: [f64; 6] = [
            HOME_JOINTS[0] + rng.random_range(-1.2..1.2),
            rng.random_range(-2.6..-0.6),
            rng.random_range(0.3..2.6),
            rng.random_range(-3.0..-0.3),
            rng.random_range(-2.5..-0.6),
            rng.random_range(-3.1..3.1),
        ];
        let p = r.fk(&q);
        let v = p.translation.vector;
        let radius = v.xy().norm();
        if v.z > 0.02 && v.z < 0.6 && radius > 0.2 && radius < 0.8 {
            return (q, p);
        }
    }
}

#[test]
fn ik_solves_1000_random_reachable_targets_below_1mm() {
    let r = Robot::ur5().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let (mut solved, mut max_pos, mut max_rot) = (0, 0.0f64, 0.0f64);
    let limits = r.joint_limits();
    for _ in 0..1000 {
        let (_, target) = random_reachable(&mut rng, &r);
        let q = r
            .ik(&target, &HOME_JOINTS)
            .expect("IK failed on a reachable target");
        for (v, (lo, hi)) in q.iter().zip(limits) {
            assert!(*v >= lo && *v <= hi, "solution outside limits: {q:?}");
        }
        let (pe, oe) = r.pose_error(&q, &target);
        max_pos = max_pos.max(pe);
        max_rot = max_rot.max(oe);
        if pe < 1e-3 {
            solved += 1;
        }
    }
    eprintln!("IK: {solved}/1000 solved, max position error {max_pos:.2e} m, max orientation error {max_rot:.2e} rad");
    assert_eq!(solved, 1000);
    assert!(max_pos < 1e-4 && max_rot < 1e-3);
}

#[test]
fn ik_local_stays_on_the_seed_branch() {
    let r = Robot::ur5().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..300 {
        let (q, target) = random_reachable(&mut rng, &r);
        let seed: [f64; 6] = std::array::from_fn(|i| q[i] + rng.random_range(-0.15..0.15));
        let sol = r.ik_local(&target, &seed).unwrap();
        let (pe, _) = r.pose_error(&sol, &target);
        assert!(pe < 1e-4);
        for i in 0..6 {
            assert!(
                (sol[i] - q[i]).abs() < 0.5,
                "branch change: {sol:?} vs {q:?}"
            );
        }
    }
}

#[test]
fn ik_respects_joint_limits_and_rejects_unreachable() {
    let r = Robot::ur5().unwrap();
    let far = Isometry3::from_parts(Translation3::new(2.0, 0.0, 0.3), tool_down(0.0));
    assert!(r.ik(&far, &HOME_JOINTS).is_err());
    let nan = Isometry3::from_parts(Translation3::new(f64::NAN, 0.0, 0.3), tool_down(0.0));
    assert!(r.ik(&nan, &HOME_JOINTS).is_err());
}

#[test]
fn from_urdf_file_reads_the_asset_and_reports_bad_files() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/ur5.urdf");
    let a = Robot::from_urdf_file(&path).unwrap();
    assert_eq!(a, Robot::ur5().unwrap());

    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.urdf");
    let e = Robot::from_urdf_file(&missing).unwrap_err().to_string();
    assert!(e.contains("missing.urdf"), "{e}");

    let bad = dir.path().join("bad.urdf");
    std::fs::write(&bad, "<robot name=\"x\"><link name=\"a\"></robot>").unwrap();
    let e = Robot::from_urdf_file(&bad).unwrap_err().to_string();
    assert!(e.contains("bad.urdf"), "{e}");

    let five = dir.path().join("five.urdf");
    let text = mpn_sim::UR5_URDF.replace(
        "<joint name=\"wrist_3_joint\" type=\"revolute\">",
        "<joint name=\"wrist_3_joint\" type=\"fixed\">",
    );
    std::fs::write(&five, text).unwrap();
    let e = Robot::from_urdf_file(&five).unwrap_err().to_string();
    assert!(
        e.contains("five.urdf") && e.contains("link `tcp`") && e.contains("5 revolute"),
        "{e}"
    );
}
