//! Executing a 7-channel joint trajectory in rapier: the arm follows it kinematically, the
//! cube is released when the gripper opens, and physics decides where the cube rests.

use nalgebra::{Isometry3, Vector3};
use rapier3d::prelude::{
    ColliderBuilder, Group, InteractionGroups, InteractionTestMode, PhysicsWorld, RigidBodyBuilder,
    RigidBodyHandle, SharedShape,
};
use serde::{Deserialize, Serialize};

use crate::convert::{arr, bowl_parts, pose, y_to_z};
use crate::robot::LinkShape;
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

fn outcome(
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

/// Checks a trajectory; `Err` is the rejection reason.
pub fn validate_trajectory(robot: &Robot, traj: &[[f32; 7]], dt: f64) -> Result<(), Failure> {
    if !(MIN_TRAJECTORY_STEPS..=MAX_TRAJECTORY_STEPS).contains(&traj.len()) {
        return Err(Failure::WrongLength { len: traj.len() });
    }
    if !(dt.is_finite() && dt >= DT_RANGE.0 && dt <= DT_RANGE.1) {
        return Err(Failure::InvalidDt { dt });
    }
    let limits = robot.joint_limits();
    for (step, row) in traj.iter().enumerate() {
        for (channel, v) in row.iter().enumerate() {
            if !v.is_finite() {
                return Err(Failure::NonFinite { step, channel });
            }
        }
        for (joint, (v, (lo, hi))) in row.iter().zip(limits).enumerate() {
            let v = *v as f64;
            if v < lo - JOINT_LIMIT_SLACK || v > hi + JOINT_LIMIT_SLACK {
                return Err(Failure::JointLimitExceeded {
                    step,
                    joint,
                    value: v,
                });
            }
        }
    }
    Ok(())
}

fn joints_of(row: &[f32; 7]) -> [f64; 6] {
    std::array::from_fn(|i| row[i] as f64)
}

/// Executes a trajectory with the default physics settings; never panics.
///
/// `traj[k]` holds the commanded joints (radians, channels 0–5) and gripper (channel 6,
/// 1.0 closed … 0.0 open) at time `k * dt`; the arm follows it exactly (linear interpolation
/// between samples, kinematic bodies). Trajectories with a wrong length, a bad `dt`, a
/// non-finite value or a joint outside its limits are **rejected** (not clamped): the
/// episode fails with the reason and nothing is simulated. Otherwise the cube, held at the
/// TCP, is released at the first sample whose gripper channel is below
/// [`RELEASE_THRESHOLD`] with the TCP's velocity at that sample; from then on rapier
/// simulates the cube against the table, the bowls and the moving arm until the cube has
/// been at rest for [`REST_DURATION`] (the arm's later motion is not simulated), it falls
/// off the table, or [`MAX_SETTLE_TIME`] passes. Before release nothing is simulated (the
/// held cube passes through obstacles).
pub fn execute(robot: &Robot, scene: &Scene, traj: &[[f32; 7]], dt: f64) -> Outcome {
    World::new(robot, scene).execute(traj, dt)
}

/// [`execute`] for a flat row-major buffer of `channels` values per sample; anything but 7
/// channels fails with [`Failure::WrongChannels`].
pub fn execute_flat(
    robot: &Robot,
    scene: &Scene,
    data: &[f32],
    channels: usize,
    dt: f64,
) -> Outcome {
    if channels != 7 || data.len() % 7 != 0 {
        let start = robot.fk(&scene.start_joints).translation.vector;
        return outcome(
            scene,
            [start.x, start.y, start.z],
            Some(Failure::WrongChannels { channels }),
            0.0,
            None,
        );
    }
    let rows: Vec<[f32; 7]> = data
        .chunks_exact(7)
        .map(|c| std::array::from_fn(|i| c[i]))
        .collect();
    execute(robot, scene, &rows, dt)
}

/// A scene ready to execute one trajectory (the rapier state is private).
pub struct World<'a> {
    robot: &'a Robot,
    scene: &'a Scene,
    phys: PhysicsWorld,
    links: Vec<Option<RigidBodyHandle>>,
}

const ENV: Group = Group::GROUP_1;
const ARM: Group = Group::GROUP_2;
const CUBE: Group = Group::GROUP_3;

fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

fn link_shape(shape: &LinkShape) -> (SharedShape, Isometry3<f64>) {
    match *shape {
        LinkShape::Box { half_extents: h } => (
            SharedShape::cuboid(h[0] as f32, h[1] as f32, h[2] as f32),
            Isometry3::identity(),
        ),
        LinkShape::Cylinder {
            radius,
            half_length,
        } => (
            SharedShape::cylinder(half_length as f32, radius as f32),
            y_to_z(),
        ),
        LinkShape::Capsule {
            radius,
            half_length,
        } => (
            SharedShape::capsule_z(half_length as f32, radius as f32),
            Isometry3::identity(),
        ),
        LinkShape::Sphere { radius } => (SharedShape::ball(radius as f32), Isometry3::identity()),
    }
}

impl<'a> World<'a> {
    /// Builds the table, the bowls and the arm (at the scene's start configuration).
    pub fn new(robot: &'a Robot, scene: &'a Scene) -> Self {
        let mut phys = PhysicsWorld::new();
        phys.gravity = rapier3d::math::Vector::new(0.0, 0.0, -GRAVITY as f32);
        phys.integration_parameters.dt = PHYSICS_DT as f32;
        let env = |b: ColliderBuilder| {
            b.friction(FRICTION as f32)
                .restitution(RESTITUTION as f32)
                .collision_groups(groups(ENV, CUBE))
        };
        let (tx, ty) = ((TABLE_X.1 - TABLE_X.0) / 2.0, (TABLE_Y.1 - TABLE_Y.0) / 2.0);
        phys.insert_collider(
            env(
                ColliderBuilder::cuboid(tx as f32, ty as f32, 0.05).translation(
                    rapier3d::math::Vector::new(
                        ((TABLE_X.0 + TABLE_X.1) / 2.0) as f32,
                        ((TABLE_Y.0 + TABLE_Y.1) / 2.0) as f32,
                        -0.05,
                    ),
                ),
            ),
            None,
        );
        for b in &scene.bowls {
            for part in bowl_parts(b) {
                let (p, s) = part.parry();
                phys.insert_collider(env(ColliderBuilder::new(s).position(p)), None);
            }
        }
        let q0 = robot.clamp(&scene.start_joints);
        let poses = robot.link_poses(&q0, 1.0);
        let mut links = Vec::with_capacity(poses.len());
        for (i, lp) in poses.iter().enumerate() {
            if !robot.link_has_colliders(i) {
                links.push(None);
                continue;
            }
            let body =
                phys.insert_body(RigidBodyBuilder::kinematic_position_based().pose(pose(lp)));
            for (local, shape) in robot.link_colliders(i) {
                let (s, fix) = link_shape(shape);
                phys.insert_collider(
                    ColliderBuilder::new(s)
                        .position(pose(&(local * fix)))
                        .friction(FRICTION as f32)
                        .restitution(RESTITUTION as f32)
                        .collision_groups(groups(ARM, CUBE)),
                    Some(body),
                );
            }
            links.push(Some(body));
        }
        World {
            robot,
            scene,
            phys,
            links,
        }
    }

    fn move_arm(&mut self, q: &[f64; 6], gripper: f64, teleport: bool) {
        let poses = self.robot.link_poses(q, gripper);
        for (h, p) in self.links.iter().zip(poses) {
            if let Some(h) = h {
                if let Some(body) = self.phys.bodies.get_mut(*h) {
                    if teleport {
                        body.set_position(pose(&p), true);
                    } else {
                        body.set_next_kinematic_position(pose(&p));
                    }
                }
            }
        }
    }

    /// Executes `traj` (see [`execute`]); never panics.
    pub fn execute(mut self, traj: &[[f32; 7]], dt: f64) -> Outcome {
        let robot = self.robot;
        let scene = self.scene;
        let start = robot
            .fk(&robot.clamp(&scene.start_joints))
            .translation
            .vector;
        let start = [start.x, start.y, start.z];
        if let Err(f) = validate_trajectory(robot, traj, dt) {
            return outcome(scene, start, Some(f), 0.0, None);
        }
        let Some(r) = traj.iter().position(|row| row[6] < RELEASE_THRESHOLD) else {
            let last = robot
                .fk(&joints_of(&traj[traj.len() - 1]))
                .translation
                .vector;
            let t_end = (traj.len() - 1) as f64 * dt;
            return outcome(
                scene,
                [last.x, last.y, last.z],
                Some(Failure::NeverReleased),
                t_end,
                None,
            );
        };
        let t_release = r as f64 * dt;
        // Arm state at time t (seconds from the first sample).
        let n = traj.len();
        let at = |t: f64| -> ([f64; 6], f64) {
            let s = (t / dt).max(0.0);
            let k = (s.floor() as usize).min(n - 1);
            let k1 = (k + 1).min(n - 1);
            let a = (s - k as f64).clamp(0.0, 1.0);
            let q = std::array::from_fn(|i| traj[k][i] as f64 * (1.0 - a) + traj[k1][i] as f64 * a);
            let g = traj[k][6] as f64 * (1.0 - a) + traj[k1][6] as f64 * a;
            (q, g)
        };
        // Release pose and TCP velocity (one-sided difference over one sample).
        let q_r = joints_of(&traj[r]);
        let x_r = robot.fk(&q_r);
        let (qa, qb, span) = if r > 0 {
            (joints_of(&traj[r - 1]), q_r, dt)
        } else {
            (q_r, joints_of(&traj[1]), dt)
        };
        let (xa, xb) = (robot.fk(&qa), robot.fk(&qb));
        let lin: Vector3<f64> = (xb.translation.vector - xa.translation.vector) / span;
        let ang: Vector3<f64> = (xb.rotation * xa.rotation.inverse()).scaled_axis() / span;

        self.move_arm(&q_r, traj[r][6] as f64, true);
        let h = CUBE_EDGE as f32 / 2.0;
        let density = (CUBE_MASS / CUBE_EDGE.powi(3)) as f32;
        let cube = self.phys.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(pose(&x_r))
                .linvel(rapier3d::math::Vector::new(
                    lin.x as f32,
                    lin.y as f32,
                    lin.z as f32,
                ))
                .angvel(rapier3d::math::Vector::new(
                    ang.x as f32,
                    ang.y as f32,
                    ang.z as f32,
                ))
                .ccd_enabled(true),
        );
        self.phys.insert_collider(
            ColliderBuilder::cuboid(h, h, h)
                .density(density)
                .friction(FRICTION as f32)
                .restitution(RESTITUTION as f32)
                .collision_groups(groups(CUBE, ENV | ARM)),
            Some(cube),
        );

        let mut t = t_release;
        let mut rest_since: Option<f64> = None;
        let max_steps = (MAX_SETTLE_TIME / PHYSICS_DT).ceil() as usize;
        let mut last = arr(self.phys.bodies[cube].translation());
        for _ in 0..max_steps {
            t += PHYSICS_DT;
            let (q, g) = at(t);
            self.move_arm(&q, g, false);
            self.phys.step();
            let body = &self.phys.bodies[cube];
            let p = arr(body.translation());
            let v = body.linvel();
            let w = body.angvel();
            if !(p.iter().all(|x| x.is_finite()) && v.is_finite() && w.is_finite()) {
                return outcome(
                    scene,
                    last,
                    Some(Failure::PhysicsDiverged),
                    t,
                    Some(t_release),
                );
            }
            last = p;
            let off_x = p[0] < TABLE_X.0 || p[0] > TABLE_X.1;
            let off_y = p[1] < TABLE_Y.0 || p[1] > TABLE_Y.1;
            if p[2] < -0.05 || ((off_x || off_y) && p[2] < 0.0) {
                return outcome(scene, p, Some(Failure::FellOffTable), t, Some(t_release));
            }
            let resting = body.is_sleeping()
                || ((v.length() as f64) < REST_LINEAR_SPEED
                    && (w.length() as f64) < REST_ANGULAR_SPEED);
            if resting {
                let since = *rest_since.get_or_insert(t);
                if t - since >= REST_DURATION {
                    return outcome(scene, p, None, since, Some(t_release));
                }
            } else {
                rest_since = None;
            }
        }
        outcome(scene, last, Some(Failure::DidNotSettle), t, Some(t_release))
    }
}
