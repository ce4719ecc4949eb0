//! `execute` and `render` against recordings made before they were rebuilt on the steppable
//! world: every case must give the recorded `Outcome` to the last bit (the `Debug` form of
//! an `f64` is its shortest round-trip representation, so equal lines mean equal bits) and
//! the recorded image digest.
//!
//! `MPN_SIM_BLESS=1 cargo test -p mpn-sim --test it golden` rewrites the recordings; do that
//! only for an intended change of the physics or the renderer and say so in the commit.

use mpn_sim::{
    demonstrate, execute, render, sample_scene, tool_down, CameraConfig, Condition, DemoConfig,
    Outcome, Robot, Scene, SceneSpec,
};
use nalgebra::{Isometry3, Translation3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const OUTCOMES: &str = "tests/it/golden/execute.txt";
const IMAGES: &str = "tests/it/golden/render.txt";

/// One trajectory to execute.
pub struct Case {
    /// Stable name (the recording's key).
    pub name: String,
    /// The scene.
    pub scene: Scene,
    /// The trajectory.
    pub traj: Vec<[f32; 7]>,
    /// Its sample period.
    pub dt: f64,
}

fn row(q: &[f64; 6], g: f32) -> [f32; 7] {
    std::array::from_fn(|i| if i < 6 { q[i] as f32 } else { g })
}

fn specs() -> [SceneSpec; 5] {
    [
        SceneSpec::default(),
        SceneSpec::conditioned(Condition::Color),
        SceneSpec::conditioned(Condition::Size),
        SceneSpec::conditioned(Condition::Shape),
        SceneSpec::six_bowls(None),
    ]
}

fn scripted(robot: &Robot, out: &mut Vec<Case>) {
    let specs = specs();
    for seed in 0..25u64 {
        let scene = sample_scene(seed, &specs[seed as usize % specs.len()]).unwrap();
        let d = demonstrate(robot, &scene, &DemoConfig::default()).unwrap();
        out.push(Case {
            name: format!("scripted seed {seed}"),
            scene,
            traj: d.joints,
            dt: d.dt,
        });
    }
    // Sample periods that are not multiples of the physics step, and one below it.
    for (k, (steps, dt)) in [
        (120, 0.04),
        (400, 0.0125),
        (60, 0.1),
        (1500, 0.003),
        (150, 0.0333),
    ]
    .into_iter()
    .enumerate()
    {
        let scene = sample_scene(100 + k as u64, &SceneSpec::default()).unwrap();
        let cfg = DemoConfig {
            steps,
            dt,
            ..DemoConfig::default()
        };
        let d = demonstrate(robot, &scene, &cfg).unwrap();
        out.push(Case {
            name: format!("scripted {steps} x {dt}"),
            scene,
            traj: d.joints,
            dt: d.dt,
        });
    }
}

/// Demonstrations cut at and just after the release: the cube settles after the end.
fn truncated(robot: &Robot, out: &mut Vec<Case>) {
    for seed in [3u64, 8] {
        let scene = sample_scene(seed, &SceneSpec::default()).unwrap();
        let d = demonstrate(robot, &scene, &DemoConfig::default()).unwrap();
        let r = d.joints.iter().position(|r| r[6] < 0.5).unwrap();
        for extra in [1, 2, 5] {
            out.push(Case {
                name: format!("truncated seed {seed} release+{extra}"),
                scene: scene.clone(),
                traj: d.joints[..r + extra].to_vec(),
                dt: d.dt,
            });
        }
    }
}

fn hand_made(robot: &Robot, out: &mut Vec<Case>) {
    let scene = sample_scene(17, &SceneSpec::default()).unwrap();
    let q = scene.start_joints;
    let mut push = |name: &str, traj: Vec<[f32; 7]>, dt: f64| {
        out.push(Case {
            name: name.to_string(),
            scene: scene.clone(),
            traj,
            dt,
        })
    };
    push("open from the start", vec![row(&q, 0.0); 50], 0.025);
    push(
        "open from the start, two samples",
        vec![row(&q, 0.0); 2],
        0.025,
    );
    push("never released", vec![row(&q, 1.0); 50], 0.025);
    let thrown = (0..40)
        .map(|k| {
            let mut q = q;
            q[0] += 3.0 * k as f64 / 40.0;
            q[1] += 0.8 * k as f64 / 40.0;
            row(&q, if k < 20 { 1.0 } else { 0.0 })
        })
        .collect();
    push("thrown", thrown, 0.01);
    let over = Isometry3::from_parts(Translation3::new(0.3, 0.3, 0.12), tool_down(0.0));
    let qo = robot.ik(&over, &q).unwrap();
    let mut drop = vec![row(&qo, 1.0); 10];
    drop.extend(vec![row(&qo, 0.0); 10]);
    push("drop on the table", drop, 0.025);
    let mut nan = vec![row(&q, 1.0); 20];
    nan[7][2] = f32::NAN;
    push("rejected: NaN", nan, 0.025);
    push("rejected: one sample", vec![row(&q, 0.0); 1], 0.025);
    push("rejected: dt", vec![row(&q, 0.0); 5], 0.0);
}

/// Seeded wild trajectories within the limits (as the proptest in `hostile.rs`).
fn wild(robot: &Robot, out: &mut Vec<Case>) {
    let scene = sample_scene(17, &SceneSpec::default()).unwrap();
    let lim = robot.joint_limits();
    for seed in 0..40u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = rng.random_range(2..30usize);
        let dt = rng.random_range(0.002..0.1);
        let traj = (0..n)
            .map(|_| {
                std::array::from_fn(|i| {
                    if i < 6 {
                        (rng.random_range(-1.0..1.0) * lim[i].1 * 0.999) as f32
                    } else {
                        rng.random_range(-0.5f32..1.5)
                    }
                })
            })
            .collect();
        out.push(Case {
            name: format!("wild {seed}"),
            scene: scene.clone(),
            traj,
            dt,
        });
    }
}

/// Every recorded case, in recording order.
pub fn cases(robot: &Robot) -> Vec<Case> {
    let mut out = Vec::new();
    scripted(robot, &mut out);
    truncated(robot, &mut out);
    hand_made(robot, &mut out);
    wild(robot, &mut out);
    out
}

/// The recording's line for a case.
pub fn line(name: &str, o: &Outcome) -> String {
    format!("{name}: {o:?}")
}

/// Compares `got` with the recording at `file` (rewriting it first when blessing).
fn check_recording(file: &str, got: &[String]) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
    if std::env::var_os("MPN_SIM_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, got.join("\n") + "\n").unwrap();
    }
    let want = std::fs::read_to_string(&path).unwrap();
    let want: Vec<&str> = want.lines().collect();
    assert_eq!(got.len(), want.len(), "number of cases in {file}");
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(g, w);
    }
}

#[test]
fn execute_reproduces_the_recorded_outcomes() {
    let robot = Robot::ur5().unwrap();
    let got: Vec<String> = cases(&robot)
        .iter()
        .map(|c| line(&c.name, &execute(&robot, &c.scene, &c.traj, c.dt)))
        .collect();
    check_recording(OUTCOMES, &got);
}

/// FNV-1a, 64 bit.
fn digest(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
    })
}

#[test]
fn render_reproduces_the_recorded_images() {
    let specs = specs();
    let wide = CameraConfig {
        width: 200,
        height: 150,
        eye: [0.2, 0.5, 0.9],
        ..CameraConfig::default()
    };
    let mut got = Vec::new();
    for seed in 0..20u64 {
        let scene = sample_scene(seed, &specs[seed as usize % specs.len()]).unwrap();
        for (name, cam) in [
            ("default", CameraConfig::default()),
            ("oblique", wide.clone()),
        ] {
            let d = digest(render(&scene, &cam).as_raw());
            got.push(format!("seed {seed} {name}: {d:016x}"));
        }
    }
    check_recording(IMAGES, &got);
}
