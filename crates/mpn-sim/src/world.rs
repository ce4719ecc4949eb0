//! The steppable binning world: the arm follows one joint-position target per control step,
//! the cube is released when the gripper opens, and rapier decides where it comes to rest.

use image::RgbImage;
use nalgebra::{Isometry3, Vector3};
use rapier3d::prelude::{
    ColliderBuilder, ColliderHandle, Group, InteractionGroups, InteractionTestMode, PhysicsWorld,
    RigidBodyBuilder, RigidBodyHandle,
};

use crate::camera::render_state;
use crate::convert::{arr, bowl_parts, iso, link_shape, pose};
use crate::outcome::{check_sample, dt_ok, judge, rejected};
use crate::{
    CameraConfig, Failure, Outcome, Robot, Scene, SimError, CUBE_EDGE, CUBE_MASS, DT_RANGE,
    FRICTION, GRAVITY, MAX_SETTLE_TIME, MAX_TRAJECTORY_STEPS, MIN_TRAJECTORY_STEPS, PHYSICS_DT,
    RELEASE_THRESHOLD, RESTITUTION, REST_ANGULAR_SPEED, REST_DURATION, REST_LINEAR_SPEED, TABLE_X,
    TABLE_Y,
};

/// Where an episode of a [`World`] stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// The cube is in the closed gripper; nothing is simulated.
    Holding,
    /// The gripper has opened: the cube is free and physics runs.
    Released,
    /// The outcome is decided (the cube rests, fell off the table, the physics diverged, or
    /// [`MAX_SETTLE_TIME`] passed since the release); [`World::step`] refuses further steps.
    Ended,
}

impl Phase {
    /// Whether the outcome is decided.
    pub fn is_ended(self) -> bool {
        self == Phase::Ended
    }
}

/// What the released cube has touched so far: everything that pushed it (a contact with a
/// non-zero impulse) in some physics step; the fingers count as the arm.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Contacts {
    /// The table top.
    pub table: bool,
    /// Indices into `scene.bowls` of the bowls touched, in order of first contact.
    pub bowls: Vec<usize>,
    /// A link of the arm (fingers included).
    pub arm: bool,
}

/// A scene with the arm at its start configuration, the cube in the closed gripper, and a
/// control period `dt`, stepped one joint-position target at a time. The rapier state is
/// private; observations are nalgebra and plain data.
///
/// # Rules
///
/// * **Samples.** The `k`-th call of [`World::step`] (from 0) commands the sample at time
///   `k · dt`, as row `k` of a trajectory does in [`crate::execute`]: 6 joint angles and the
///   gripper channel. The first step therefore places the arm at its first sample (a
///   closed-loop environment typically takes [`World::joints`] as that first step). The arm
///   follows the samples exactly, linearly interpolated in between. A target with a wrong
///   length, a non-finite value or a joint outside its limits is an error and changes
///   nothing (it is not clamped).
/// * **Release.** The cube is released at the first sample whose gripper channel is below
///   [`RELEASE_THRESHOLD`], at the TCP with the TCP's velocity over the sample before it
///   (over the one after it when the very first sample releases: the release then takes
///   effect with the second step). Before the release nothing is simulated: the held cube
///   passes through obstacles, and closing the gripper again does not re-grasp.
/// * **Physics.** After the release rapier runs at [`PHYSICS_DT`]; the physics steps up to
///   time `k · dt` run during the step that commands sample `k`.
/// * **End.** The outcome is decided when the cube has been at rest for [`REST_DURATION`],
///   leaves the table, the physics diverges, or [`MAX_SETTLE_TIME`] has been simulated since
///   the release; from then on [`World::step`] fails with [`SimError::EpisodeOver`] and
///   [`World::outcome`] holds the result. At most [`MAX_TRAJECTORY_STEPS`] steps are taken.
/// * **Finish.** [`World::finish`] may be called at any time: a released cube settles with
///   the arm holding its last sample for what is left of [`MAX_SETTLE_TIME`]; a cube still
///   held fails with [`Failure::NeverReleased`] (or [`Failure::WrongLength`] with fewer than
///   [`MIN_TRAJECTORY_STEPS`] steps). Stepping a trajectory and finishing gives exactly what
///   [`crate::execute`] gives for it.
///
/// # Example
///
/// ```
/// use mpn_sim::*;
/// let robot = Robot::ur5()?;
/// let scene = sample_scene(3, &SceneSpec::default())?;
/// let demo = demonstrate(&robot, &scene, &DemoConfig::default())?;
/// let mut world = World::new(&robot, &scene, demo.dt)?;
/// for row in &demo.joints {
///     if world.step(&row.map(f64::from))?.is_ended() {
///         break;
///     }
/// }
/// assert!(world.contacts().bowls.contains(&scene.target));
/// assert_eq!(world.finish(), execute(&robot, &scene, &demo.joints, demo.dt));
/// # Ok::<(), SimError>(())
/// ```
pub struct World {
    robot: Robot,
    scene: Scene,
    dt: f64,
    phys: PhysicsWorld,
    links: Vec<Option<RigidBodyHandle>>,
    /// What each environment and arm collider (by arena index) belongs to.
    owners: Vec<Option<Owner>>,
    samples: Vec<[f64; 7]>,
    cube: Option<(RigidBodyHandle, ColliderHandle)>,
    state: State,
    contacts: Contacts,
    track_contacts: bool,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Owner {
    Table,
    Bowl(usize),
    Arm,
}

enum State {
    Holding,
    /// The first sample released: the release velocity needs the second.
    AwaitingSecondSample,
    Falling(Fall),
    Ended(Outcome),
}

/// The simulation after the release.
#[derive(Clone, Copy)]
struct Fall {
    t_release: f64,
    /// Simulated time of the last physics step, from the first sample.
    t: f64,
    substeps: usize,
    rest_since: Option<f64>,
    /// The cube's last finite position.
    last: [f64; 3],
}

const ENV: Group = Group::GROUP_1;
const ARM: Group = Group::GROUP_2;
const CUBE: Group = Group::GROUP_3;

fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

fn joints_of(row: &[f64; 7]) -> [f64; 6] {
    std::array::from_fn(|i| row[i])
}

/// Most physics steps after the release.
fn max_substeps() -> usize {
    (MAX_SETTLE_TIME / PHYSICS_DT).ceil() as usize
}

/// The commanded arm (joints, gripper) at time `t`, linearly interpolated between the
/// samples. `None` while the next sample is still to come, unless `last` says the samples
/// are all there (then the arm holds the last one).
fn arm_at(samples: &[[f64; 7]], dt: f64, t: f64, last: bool) -> Option<([f64; 6], f64)> {
    let n = samples.len();
    let s = (t / dt).max(0.0);
    let k = s.floor() as usize;
    let end = n.saturating_sub(1);
    if !last && k >= end {
        return None;
    }
    let k = k.min(end);
    let k1 = (k + 1).min(end);
    let a = (s - k as f64).clamp(0.0, 1.0);
    let (r0, r1) = (&samples[k], &samples[k1]);
    let q = std::array::from_fn(|i| r0[i] * (1.0 - a) + r1[i] * a);
    Some((q, r0[6] * (1.0 - a) + r1[6] * a))
}

impl World {
    /// Builds the table, the bowls and the arm (at the scene's start configuration, clamped
    /// into the joint limits) for control period `dt` (seconds, within [`DT_RANGE`]).
    pub fn new(robot: &Robot, scene: &Scene, dt: f64) -> Result<World, SimError> {
        if !dt_ok(dt) {
            return Err(SimError::InvalidArgument {
                what: "dt",
                message: format!("{dt} is outside {DT_RANGE:?}"),
            });
        }
        Ok(World::build(robot, scene, dt, true))
    }

    /// [`World::new`] for a `dt` known to be valid; [`crate::execute`] never looks at the
    /// contacts and leaves `track_contacts` off, which spares it a graph walk per physics
    /// step.
    pub(crate) fn build(robot: &Robot, scene: &Scene, dt: f64, track_contacts: bool) -> World {
        let mut phys = PhysicsWorld::new();
        phys.gravity = rapier3d::math::Vector::new(0.0, 0.0, -GRAVITY as f32);
        phys.integration_parameters.dt = PHYSICS_DT as f32;
        let mut owners = Vec::new();
        let env = |b: ColliderBuilder| {
            b.friction(FRICTION as f32)
                .restitution(RESTITUTION as f32)
                .collision_groups(groups(ENV, CUBE))
        };
        let (tx, ty) = ((TABLE_X.1 - TABLE_X.0) / 2.0, (TABLE_Y.1 - TABLE_Y.0) / 2.0);
        let table = ColliderBuilder::cuboid(tx as f32, ty as f32, 0.05).translation(
            rapier3d::math::Vector::new(
                ((TABLE_X.0 + TABLE_X.1) / 2.0) as f32,
                ((TABLE_Y.0 + TABLE_Y.1) / 2.0) as f32,
                -0.05,
            ),
        );
        let h = phys.insert_collider(env(table), None);
        own(&mut owners, h, Owner::Table);
        for (i, b) in scene.bowls.iter().enumerate() {
            for part in bowl_parts(b) {
                let (p, s) = part.parry();
                let h = phys.insert_collider(env(ColliderBuilder::new(s).position(p)), None);
                own(&mut owners, h, Owner::Bowl(i));
            }
        }
        let links = arm_bodies(
            &mut phys,
            &mut owners,
            robot,
            &robot.clamp(&scene.start_joints),
        );
        World {
            robot: robot.clone(),
            scene: scene.clone(),
            dt,
            phys,
            links,
            owners,
            samples: Vec::new(),
            cube: None,
            state: State::Holding,
            contacts: Contacts::default(),
            track_contacts,
        }
    }

    /// Commands the next sample `target` = 6 joint angles (radians) and the gripper channel
    /// (1.0 closed … 0.0 open) and runs the physics up to its time (see the rules on
    /// [`World`]). Errors, which leave the world unchanged: [`SimError::InvalidArgument`]
    /// for a target that is not 7 finite values with the joints within their limits,
    /// [`SimError::EpisodeOver`] once the outcome is decided or after
    /// [`MAX_TRAJECTORY_STEPS`] steps.
    pub fn step(&mut self, target: &[f64]) -> Result<Phase, SimError> {
        let over = |reason| SimError::EpisodeOver {
            steps: self.samples.len(),
            reason,
        };
        if let State::Ended(_) = self.state {
            return Err(over("the outcome is decided"));
        }
        if self.samples.len() >= MAX_TRAJECTORY_STEPS {
            return Err(over("the step limit MAX_TRAJECTORY_STEPS is reached"));
        }
        let row: [f64; 7] = target.try_into().map_err(|_| SimError::InvalidArgument {
            what: "target",
            message: format!(
                "{} values, expected 7 (6 joint angles and the gripper)",
                target.len()
            ),
        })?;
        let limits = self.robot.joint_limits();
        check_sample(&limits, &row, self.samples.len()).map_err(|f| SimError::InvalidArgument {
            what: "target",
            message: f.to_string(),
        })?;
        Ok(self.advance(row))
    }

    /// [`World::step`] for a sample known to be valid, before the end.
    pub(crate) fn advance(&mut self, row: [f64; 7]) -> Phase {
        self.samples.push(row);
        let k = self.samples.len() - 1;
        match self.state {
            State::Holding if row[6] < f64::from(RELEASE_THRESHOLD) => {
                if k == 0 {
                    self.state = State::AwaitingSecondSample;
                } else {
                    self.release(k);
                }
            }
            State::AwaitingSecondSample => self.release(0),
            _ => {}
        }
        self.simulate(false);
        self.phase()
    }

    /// Inserts the cube at the TCP of sample `r` with the TCP's velocity over one sample.
    fn release(&mut self, r: usize) {
        let (robot, dt) = (&self.robot, self.dt);
        let q_r = joints_of(&self.samples[r]);
        let x_r = robot.fk(&q_r);
        let (qa, qb) = if r > 0 {
            (joints_of(&self.samples[r - 1]), q_r)
        } else {
            (q_r, joints_of(&self.samples[1]))
        };
        let (xa, xb) = (robot.fk(&qa), robot.fk(&qb));
        let lin: Vector3<f64> = (xb.translation.vector - xa.translation.vector) / dt;
        let ang: Vector3<f64> = (xb.rotation * xa.rotation.inverse()).scaled_axis() / dt;
        self.move_arm(&q_r, self.samples[r][6], true);
        let v = |v: Vector3<f64>| rapier3d::math::Vector::new(v.x as f32, v.y as f32, v.z as f32);
        let body = self.phys.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(pose(&x_r))
                .linvel(v(lin))
                .angvel(v(ang))
                .ccd_enabled(true),
        );
        let h = CUBE_EDGE as f32 / 2.0;
        let collider = self.phys.insert_collider(
            ColliderBuilder::cuboid(h, h, h)
                .density((CUBE_MASS / CUBE_EDGE.powi(3)) as f32)
                .friction(FRICTION as f32)
                .restitution(RESTITUTION as f32)
                .collision_groups(groups(CUBE, ENV | ARM)),
            Some(body),
        );
        self.cube = Some((body, collider));
        let t_release = r as f64 * dt;
        self.state = State::Falling(Fall {
            t_release,
            t: t_release,
            substeps: 0,
            rest_since: None,
            last: arr(self.phys.bodies[body].translation()),
        });
    }

    /// Runs the physics steps whose arm pose the samples so far determine (all that are
    /// left when `last`), ending the episode when its outcome is decided.
    fn simulate(&mut self, last: bool) {
        let State::Falling(mut fall) = self.state else {
            return;
        };
        self.state = match self.run(&mut fall, last) {
            Some(outcome) => State::Ended(outcome),
            None => State::Falling(fall),
        };
    }

    fn run(&mut self, fall: &mut Fall, last: bool) -> Option<Outcome> {
        let (body, collider) = self.cube?;
        let t_release = fall.t_release;
        while fall.substeps < max_substeps() {
            let t = fall.t + PHYSICS_DT;
            let (q, g) = arm_at(&self.samples, self.dt, t, last)?;
            fall.t = t;
            fall.substeps += 1;
            self.move_arm(&q, g, false);
            self.phys.step();
            self.note_contacts(collider);
            let b = &self.phys.bodies[body];
            let (p, v, w) = (arr(b.translation()), b.linvel(), b.angvel());
            let done = |failure, at, t_rest| {
                Some(judge(&self.scene, at, failure, t_rest, Some(t_release)))
            };
            if !(p.iter().all(|x| x.is_finite()) && v.is_finite() && w.is_finite()) {
                return done(Some(Failure::PhysicsDiverged), fall.last, t);
            }
            fall.last = p;
            let off_x = p[0] < TABLE_X.0 || p[0] > TABLE_X.1;
            let off_y = p[1] < TABLE_Y.0 || p[1] > TABLE_Y.1;
            if p[2] < -0.05 || ((off_x || off_y) && p[2] < 0.0) {
                return done(Some(Failure::FellOffTable), p, t);
            }
            let resting = b.is_sleeping()
                || ((v.length() as f64) < REST_LINEAR_SPEED
                    && (w.length() as f64) < REST_ANGULAR_SPEED);
            if resting {
                let since = *fall.rest_since.get_or_insert(t);
                if t - since >= REST_DURATION {
                    return done(None, p, since);
                }
            } else {
                fall.rest_since = None;
            }
        }
        Some(self.unsettled(fall))
    }

    fn unsettled(&self, fall: &Fall) -> Outcome {
        let failure = Some(Failure::DidNotSettle);
        judge(
            &self.scene,
            fall.last,
            failure,
            fall.t,
            Some(fall.t_release),
        )
    }

    fn note_contacts(&mut self, cube: ColliderHandle) {
        if !self.track_contacts {
            return;
        }
        let c = &mut self.contacts;
        for pair in self.phys.narrow_phase.contact_pairs_with(cube) {
            let other = if pair.collider1 == cube {
                pair.collider2
            } else {
                pair.collider1
            };
            let Some(owner) = self
                .owners
                .get(other.into_raw_parts().0 as usize)
                .copied()
                .flatten()
            else {
                continue;
            };
            let seen = match owner {
                Owner::Table => c.table,
                Owner::Arm => c.arm,
                Owner::Bowl(i) => c.bowls.contains(&i),
            };
            // Contact points include speculative ones (up to rapier's prediction distance,
            // and possibly recycled from an earlier step); a push is a real touch.
            if seen || !pair.has_any_active_contact() || pair.total_impulse_magnitude() <= 0.0 {
                continue;
            }
            match owner {
                Owner::Table => c.table = true,
                Owner::Arm => c.arm = true,
                Owner::Bowl(i) => c.bowls.push(i),
            }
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

    /// Ends the episode and judges it (see the rules on [`World`]): the same [`Outcome`]
    /// as [`crate::execute`] for the samples stepped so far.
    pub fn finish(mut self) -> Outcome {
        match std::mem::replace(&mut self.state, State::Holding) {
            State::Ended(outcome) => outcome,
            State::Falling(mut fall) => match self.run(&mut fall, true) {
                Some(outcome) => outcome,
                // Unreachable: with `last` the run never waits for a sample.
                None => self.unsettled(&fall),
            },
            State::Holding | State::AwaitingSecondSample => self.never_released(),
        }
    }

    fn never_released(&self) -> Outcome {
        let n = self.samples.len();
        if n < MIN_TRAJECTORY_STEPS {
            return rejected(&self.robot, &self.scene, Failure::WrongLength { len: n });
        }
        let last = self.robot.fk(&joints_of(&self.samples[n - 1]));
        let p = last.translation.vector;
        let t_end = (n - 1) as f64 * self.dt;
        let failure = Some(Failure::NeverReleased);
        judge(&self.scene, [p.x, p.y, p.z], failure, t_end, None)
    }

    /// Where the episode stands.
    pub fn phase(&self) -> Phase {
        match self.state {
            State::Holding => Phase::Holding,
            State::AwaitingSecondSample | State::Falling(_) => Phase::Released,
            State::Ended(_) => Phase::Ended,
        }
    }

    /// The outcome, once it is decided ([`Phase::Ended`]).
    pub fn outcome(&self) -> Option<&Outcome> {
        match &self.state {
            State::Ended(outcome) => Some(outcome),
            _ => None,
        }
    }

    /// Steps taken (samples commanded).
    pub fn steps(&self) -> usize {
        self.samples.len()
    }

    /// The control period, seconds.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The robot.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The arm at the latest sample: 6 joint angles and the gripper channel; before the
    /// first step, the clamped start configuration with the gripper closed (1.0).
    pub fn joints(&self) -> [f64; 7] {
        match self.samples.last() {
            Some(row) => *row,
            None => {
                let q = self.robot.clamp(&self.scene.start_joints);
                std::array::from_fn(|i| if i < 6 { q[i] } else { 1.0 })
            }
        }
    }

    /// Pose of the cube (its centre and axes) in the base frame: the TCP of
    /// [`World::joints`] until the physics takes over, then the simulated cube.
    pub fn cube_pose(&self) -> Isometry3<f64> {
        match self.cube {
            Some((body, _)) => iso(self.phys.bodies[body].position()),
            None => self.robot.fk(&joints_of(&self.joints())),
        }
    }

    /// What the released cube has touched so far.
    pub fn contacts(&self) -> &Contacts {
        &self.contacts
    }

    /// Camera image of the current state: the table and bowls as [`crate::render`] draws
    /// them, plus the arm at [`World::joints`] (its collision shapes) and the cube at
    /// [`World::cube_pose`], shaded alike. Deterministic, as `render`.
    pub fn render(&self, cam: &CameraConfig) -> RgbImage {
        let (q, cube) = (self.joints(), self.cube_pose());
        render_state(&self.robot, &self.scene, &q, &cube, cam)
    }
}

fn own(owners: &mut Vec<Option<Owner>>, h: ColliderHandle, owner: Owner) {
    let i = h.into_raw_parts().0 as usize;
    if owners.len() <= i {
        owners.resize(i + 1, None);
    }
    owners[i] = Some(owner);
}

/// One kinematic body per link with colliders, at configuration `q` (gripper closed).
fn arm_bodies(
    phys: &mut PhysicsWorld,
    owners: &mut Vec<Option<Owner>>,
    robot: &Robot,
    q: &[f64; 6],
) -> Vec<Option<RigidBodyHandle>> {
    let poses = robot.link_poses(q, 1.0);
    let mut links = Vec::with_capacity(poses.len());
    for (i, lp) in poses.iter().enumerate() {
        if !robot.link_has_colliders(i) {
            links.push(None);
            continue;
        }
        let body = phys.insert_body(RigidBodyBuilder::kinematic_position_based().pose(pose(lp)));
        for (local, shape) in robot.link_colliders(i) {
            let (s, fix) = link_shape(shape);
            let h = phys.insert_collider(
                ColliderBuilder::new(s)
                    .position(pose(&(local * fix)))
                    .friction(FRICTION as f32)
                    .restitution(RESTITUTION as f32)
                    .collision_groups(groups(ARM, CUBE)),
                Some(body),
            );
            own(owners, h, Owner::Arm);
        }
        links.push(Some(body));
    }
    links
}
