//! The scripted demonstrator: above the target, descend, open, retreat.

use nalgebra::{Isometry3, Translation3};
use serde::{Deserialize, Serialize};

use crate::outcome::DT_RANGE;
use crate::robot::tool_down;
use crate::{Robot, Scene, SimError};

/// Settings of the scripted demonstrator. Phase fractions are of the total duration
/// `(steps - 1) * dt` and must sum to at most 1 (the remainder holds the final pose).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DemoConfig {
    /// Number of samples T (default 200).
    pub steps: usize,
    /// Sample period, seconds (default 0.025, so 200 samples span 4.975 s).
    pub dt: f64,
    /// TCP height above the table for the approach waypoint, metres (default 0.20).
    pub approach_height: f64,
    /// TCP height above the target bowl's rim at release, metres (default 0.045: the held
    /// cube's bottom is 2.5 cm above the rim).
    pub release_clearance: f64,
    /// Upward retreat after opening, metres (default 0.08; 0 makes the last phase a hold).
    pub retreat: f64,
    /// Fractions of the duration for: move to approach, descend, open, retreat
    /// (default `[0.40, 0.20, 0.15, 0.20]`, then 5 % hold).
    pub phases: [f64; 4],
}

impl DemoConfig {
    /// Names accepted by [`DemoConfig::by_name`].
    pub const NAMES: [&'static str; 2] = ["retreat", "hold"];

    /// Approach, descend, open, then retreat 8 cm upward (the [`Default`]).
    pub fn retreat() -> Self {
        Self::default()
    }

    /// Approach, descend, open, then stay at the release pose to the end (phases
    /// `[0.45, 0.25, 0.15, 0.10]` + 5 % hold, no retreat). The trajectory then ends where the
    /// cube is let go, so a DMP's goal *is* the release pose: the goal is what a policy
    /// predicts most precisely, while with a retreat the release pose is an offset from the
    /// goal that the forcing term has to carry.
    pub fn hold() -> Self {
        DemoConfig {
            retreat: 0.0,
            phases: [0.45, 0.25, 0.15, 0.10],
            ..Self::default()
        }
    }

    /// The demonstrator called `name` (one of [`DemoConfig::NAMES`]).
    pub fn by_name(name: &str) -> Result<Self, SimError> {
        match name {
            "retreat" => Ok(Self::retreat()),
            "hold" => Ok(Self::hold()),
            _ => Err(SimError::InvalidArgument {
                what: "demonstrator",
                message: format!(
                    "unknown demonstrator `{name}`; expected one of {}",
                    Self::NAMES.join(", ")
                ),
            }),
        }
    }
}

impl Default for DemoConfig {
    fn default() -> Self {
        DemoConfig {
            steps: 200,
            dt: 0.025,
            approach_height: 0.20,
            release_clearance: 0.045,
            retreat: 0.08,
            phases: [0.40, 0.20, 0.15, 0.20],
        }
    }
}

/// A demonstration: `joints[k]` = 6 joint angles (radians) + gripper (1 closed … 0 open)
/// at time `k * dt`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Demonstration {
    /// T rows of 7 channels.
    pub joints: Vec<[f32; 7]>,
    /// Sample period, seconds.
    pub dt: f64,
}

/// Minimum-jerk profile `10τ³ − 15τ⁴ + 6τ⁵` on `[0, 1]` (clamped).
pub fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

/// Yaw of the TCP x axis (finger direction) used for a bowl at `(x, y)`: the home yaw
/// (−π/2, fingers along −y when facing +x) turned by the bearing of the bowl, so the wrist
/// keeps the orientation it has relative to the shoulder.
pub fn grasp_yaw(x: f64, y: f64) -> f64 {
    y.atan2(x) - std::f64::consts::FRAC_PI_2
}

/// Largest single-joint change allowed from the start to the approach solution, radians.
const MAX_APPROACH_JUMP: f64 = 2.0;
/// Largest single-joint change allowed between the later waypoints, radians.
const MAX_STEP_JUMP: f64 = 1.0;

fn check_jump(a: &[f64; 6], b: &[f64; 6], limit: f64, waypoint: &str) -> Result<(), SimError> {
    for j in 0..6 {
        let d = (a[j] - b[j]).abs();
        if d > limit {
            return Err(SimError::Discontinuous {
                waypoint: waypoint.to_string(),
                joint: j,
                jump_rad: d,
            });
        }
    }
    Ok(())
}

fn solve(
    robot: &Robot,
    target: &Isometry3<f64>,
    seed: &[f64; 6],
    what: &str,
) -> Result<[f64; 6], SimError> {
    robot
        .ik_local(target, seed)
        .or_else(|_| robot.ik(target, seed))
        .map_err(|e| match e {
            SimError::IkFailed {
                position_error_m,
                orientation_error_rad,
                ..
            } => SimError::IkFailed {
                context: what.to_string(),
                position_error_m,
                orientation_error_rad,
            },
            other => other,
        })
}

/// The waypoints of a demonstration in joint space: start, approach, release, retreat.
pub fn demo_waypoints(
    robot: &Robot,
    scene: &Scene,
    cfg: &DemoConfig,
) -> Result<[[f64; 6]; 4], SimError> {
    let q0 = scene.start_joints;
    if !robot.within_limits(&q0, 0.0) {
        return Err(SimError::InvalidArgument {
            what: "scene.start_joints",
            message: format!("{q0:?} is outside the joint limits"),
        });
    }
    let b = scene
        .bowls
        .get(scene.target)
        .ok_or_else(|| SimError::InvalidArgument {
            what: "scene.target",
            message: format!(
                "index {} but the scene has {} bowls",
                scene.target,
                scene.bowls.len()
            ),
        })?;
    let rot = tool_down(grasp_yaw(b.x, b.y));
    let at = |z: f64| Isometry3::from_parts(Translation3::new(b.x, b.y, z), rot);
    let z_release = b.height() + cfg.release_clearance;
    let qa = solve(
        robot,
        &at(cfg.approach_height.max(z_release)),
        &q0,
        "approach above target bowl",
    )?;
    check_jump(&q0, &qa, MAX_APPROACH_JUMP, "approach")?;
    let qb = solve(robot, &at(z_release), &qa, "release above target bowl")?;
    check_jump(&qa, &qb, MAX_STEP_JUMP, "release")?;
    let qc = solve(robot, &at(z_release + cfg.retreat), &qb, "retreat")?;
    check_jump(&qb, &qc, MAX_STEP_JUMP, "retreat")?;
    Ok([q0, qa, qb, qc])
}

/// Scripted demonstration for `scene`: from the start pose with the cube in hand, move
/// above the target bowl (tool down, yaw from [`grasp_yaw`]), descend to the release
/// height, open the gripper with a minimum-jerk ramp while still, and retreat upward.
/// Waypoints are solved by IK seeded from the previous one (same branch; a jump larger
/// than 2 rad on the approach or 1 rad later is an error) and joined by minimum-jerk
/// joint-space segments; the result is sampled at `cfg.steps` instants `k * cfg.dt`.
pub fn demonstrate(
    robot: &Robot,
    scene: &Scene,
    cfg: &DemoConfig,
) -> Result<Demonstration, SimError> {
    if cfg.steps < 10 || cfg.steps > crate::outcome::MAX_TRAJECTORY_STEPS {
        return Err(SimError::InvalidArgument {
            what: "cfg.steps",
            message: format!(
                "{} is outside 10..={}",
                cfg.steps,
                crate::outcome::MAX_TRAJECTORY_STEPS
            ),
        });
    }
    if !(cfg.dt.is_finite() && cfg.dt >= DT_RANGE.0 && cfg.dt <= DT_RANGE.1) {
        return Err(SimError::InvalidArgument {
            what: "cfg.dt",
            message: format!("{} is outside {:?}", cfg.dt, DT_RANGE),
        });
    }
    let sum: f64 = cfg.phases.iter().sum();
    if cfg.phases.iter().any(|p| !(p.is_finite() && *p > 0.0)) || sum > 1.0 + 1e-9 {
        return Err(SimError::InvalidArgument {
            what: "cfg.phases",
            message: format!("{:?} must be positive and sum to at most 1", cfg.phases),
        });
    }
    let [q0, qa, qb, qc] = demo_waypoints(robot, scene, cfg)?;
    let total = (cfg.steps - 1) as f64 * cfg.dt;
    let mut bounds = [0.0; 5];
    for i in 0..4 {
        bounds[i + 1] = bounds[i] + cfg.phases[i] * total;
    }
    let lerp = |a: &[f64; 6], b: &[f64; 6], s: f64| -> [f64; 6] {
        std::array::from_fn(|i| a[i] + (b[i] - a[i]) * s)
    };
    let phase = |t: f64, i: usize| min_jerk((t - bounds[i]) / (bounds[i + 1] - bounds[i]));
    let joints = (0..cfg.steps)
        .map(|k| {
            let t = k as f64 * cfg.dt;
            let (q, g) = if t < bounds[1] {
                (lerp(&q0, &qa, phase(t, 0)), 1.0)
            } else if t < bounds[2] {
                (lerp(&qa, &qb, phase(t, 1)), 1.0)
            } else if t < bounds[3] {
                (qb, 1.0 - phase(t, 2))
            } else {
                (lerp(&qb, &qc, phase(t, 3)), 0.0)
            };
            std::array::from_fn(|i| if i < 6 { q[i] as f32 } else { g as f32 })
        })
        .collect();
    Ok(Demonstration { joints, dt: cfg.dt })
}
