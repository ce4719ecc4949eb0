//! The rules of an episode: the world's physical constants, the checks a trajectory sample
//! must pass, and how an episode is judged into an [`Outcome`].

use serde::{Deserialize, Serialize};

use crate::{Robot, Scene};

/// Physics time step, seconds (240 Hz; 6 steps per trajectory sample at the default dt).
pub const PHYSICS_DT: f64 = 1.0 / 240.0;
/// Gravity along −z, m/s².
pub const GRAVITY: f64 = 9.81;
/// Edge of the cube, metres.
pub const CUBE_EDGE: f64 = 0.04;
/// Mass of the cube, kg (density 625 kg/m³, a wooden block).
pub const CUBE_MASS: f64 = 0.04;
/// Friction coefficient of every surface (combined by rapier's default rule: average).
pub const FRICTION: f64 = 0.6;
/// Restitution of every surface.
pub const RESTITUTION: f64 = 0.1;
/// The gripper releases the cube at the first sample whose gripper channel is below this.
pub const RELEASE_THRESHOLD: f32 = 0.5;
/// The cube is at rest when its speed stays below this (m/s) …
pub const REST_LINEAR_SPEED: f64 = 0.01;
/// … and its angular speed below this (rad/s) …
pub const REST_ANGULAR_SPEED: f64 = 0.2;
/// … for this long, seconds.
pub const REST_DURATION: f64 = 0.2;
/// Longest simulated time after release before the episode fails with
/// [`Failure::DidNotSettle`], seconds.
pub const MAX_SETTLE_TIME: f64 = 4.0;
/// Table top extent in x (the top is the plane z = 0), metres.
pub const TABLE_X: (f64, f64) = (-0.35, 1.05);
/// Table top extent in y, metres.
pub const TABLE_Y: (f64, f64) = (-0.8, 0.8);
/// Shortest trajectory accepted, samples.
pub const MIN_TRAJECTORY_STEPS: usize = 2;
/// Longest trajectory accepted, samples.
pub const MAX_TRAJECTORY_STEPS: usize = 10_000;
/// Accepted sample period range, seconds.
pub const DT_RANGE: (f64, f64) = (1e-3, 0.5);
/// Slack on joint limits when validating trajectories, radians.
pub const JOINT_LIMIT_SLACK: f64 = 1e-6;

/// Why an episode failed. `Outcome::failure` is `None` exactly when the episode succeeded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "reason")]
pub enum Failure {
    /// The trajectory has too few or too many samples (rejected, not executed).
    WrongLength {
        /// Number of samples given.
        len: usize,
    },
    /// A flat trajectory does not have 7 channels per sample (rejected, not executed).
    WrongChannels {
        /// Channels given (or the flat length when it is not a multiple of the channels).
        channels: usize,
    },
    /// The sample period is not finite or outside [`DT_RANGE`] (rejected).
    InvalidDt {
        /// The dt given.
        dt: f64,
    },
    /// A value is NaN or infinite (rejected).
    NonFinite {
        /// Sample index.
        step: usize,
        /// Channel index (0–5 joints, 6 gripper).
        channel: usize,
    },
    /// A joint is outside its limits (rejected, not clamped).
    JointLimitExceeded {
        /// Sample index.
        step: usize,
        /// Joint index.
        joint: usize,
        /// The offending value, radians.
        value: f64,
    },
    /// The gripper channel never went below [`RELEASE_THRESHOLD`]: the cube stays in hand.
    NeverReleased,
    /// The cube left the table top (fell to the floor or off the edge).
    FellOffTable,
    /// The cube was still moving [`MAX_SETTLE_TIME`] after release.
    DidNotSettle,
    /// The physics state became non-finite.
    PhysicsDiverged,
    /// The cube came to rest on the table outside every bowl.
    MissedBowls,
    /// The cube came to rest in a bowl other than the target.
    WrongBowl {
        /// The bowl it rests in.
        landed_in: usize,
    },
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::WrongLength { len } => write!(
                f,
                "trajectory has {len} samples, expected {MIN_TRAJECTORY_STEPS}..={MAX_TRAJECTORY_STEPS}"
            ),
            Failure::WrongChannels { channels } => {
                write!(f, "trajectory has {channels} channels, expected 7")
            }
            Failure::InvalidDt { dt } => write!(f, "invalid sample period dt = {dt}"),
            Failure::NonFinite { step, channel } => {
                write!(f, "non-finite value at step {step}, channel {channel}")
            }
            Failure::JointLimitExceeded { step, joint, value } => {
                write!(f, "joint {joint} = {value} rad at step {step} exceeds its limits")
            }
            Failure::NeverReleased => f.write_str("the cube was never released"),
            Failure::FellOffTable => f.write_str("the cube fell off the table"),
            Failure::DidNotSettle => f.write_str("the cube did not come to rest"),
            Failure::PhysicsDiverged => f.write_str("the physics state became non-finite"),
            Failure::MissedBowls => f.write_str("the cube rests outside every bowl"),
            Failure::WrongBowl { landed_in } => write!(f, "the cube rests in bowl {landed_in}"),
        }
    }
}

/// Result of executing a trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// Index of the bowl whose interior holds the resting cube.
    pub landed_in: Option<usize>,
    /// Where the cube's centre ended (base frame, metres). For rejected trajectories: the
    /// TCP at the start configuration (the cube never moved); when never released: the TCP
    /// at the last sample.
    pub landing: [f64; 3],
    /// Plan-view distance from `landing` to the target bowl's centre, centimetres.
    pub target_error_cm: f64,
    /// Simulated time, from the first trajectory sample, at which the cube came to rest,
    /// seconds (the end of the simulated time when it did not).
    pub time_to_rest: f64,
    /// Time of release from the first trajectory sample, seconds (`None` if not released).
    pub release_time: Option<f64>,
    /// `landed_in == Some(scene.target)` and nothing went wrong.
    pub success: bool,
    /// Why it failed (`None` iff `success`).
    pub failure: Option<Failure>,
}

/// Judges an episode from where the cube ended: the bowl holding it, the target error and,
/// when nothing else went wrong, success or the miss.
pub(crate) fn judge(
    scene: &Scene,
    landing: [f64; 3],
    failure: Option<Failure>,
    t_rest: f64,
    release: Option<f64>,
) -> Outcome {
    let tb = scene.bowls.get(scene.target);
    let target_error_cm = match tb {
        Some(b) => 100.0 * (landing[0] - b.x).hypot(landing[1] - b.y),
        None => f64::NAN,
    };
    let landed_in = match failure {
        Some(Failure::FellOffTable | Failure::PhysicsDiverged) => None,
        Some(Failure::NeverReleased) => None,
        _ if release.is_none() => None,
        _ => scene.bowl_containing(landing),
    };
    let failure = match failure {
        Some(f) => Some(f),
        None => match landed_in {
            Some(i) if i == scene.target => None,
            Some(i) => Some(Failure::WrongBowl { landed_in: i }),
            None => Some(Failure::MissedBowls),
        },
    };
    Outcome {
        landed_in,
        landing,
        target_error_cm,
        time_to_rest: t_rest,
        release_time: release,
        success: failure.is_none(),
        failure,
    }
}

/// The outcome of a trajectory rejected for `failure` before anything moved: the cube is
/// where the TCP is at the (clamped) start configuration.
pub(crate) fn rejected(robot: &Robot, scene: &Scene, failure: Failure) -> Outcome {
    let start = robot
        .fk(&robot.clamp(&scene.start_joints))
        .translation
        .vector;
    judge(scene, [start.x, start.y, start.z], Some(failure), 0.0, None)
}

/// Whether `dt` is an accepted sample period (finite, within [`DT_RANGE`]).
pub(crate) fn dt_ok(dt: f64) -> bool {
    dt.is_finite() && dt >= DT_RANGE.0 && dt <= DT_RANGE.1
}

/// Checks one sample (`step` is its index, for the reason): every channel finite, every
/// joint within `limits` (with [`JOINT_LIMIT_SLACK`]).
pub(crate) fn check_sample(
    limits: &[(f64, f64); 6],
    row: &[f64; 7],
    step: usize,
) -> Result<(), Failure> {
    for (channel, v) in row.iter().enumerate() {
        if !v.is_finite() {
            return Err(Failure::NonFinite { step, channel });
        }
    }
    for (joint, (&v, &(lo, hi))) in row.iter().zip(limits).enumerate() {
        if v < lo - JOINT_LIMIT_SLACK || v > hi + JOINT_LIMIT_SLACK {
            return Err(Failure::JointLimitExceeded {
                step,
                joint,
                value: v,
            });
        }
    }
    Ok(())
}

/// A trajectory sample in `f64` (exact: every `f32` is an `f64`).
pub(crate) fn widen(row: &[f32; 7]) -> [f64; 7] {
    row.map(f64::from)
}
