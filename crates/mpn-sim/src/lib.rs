//! The binning world: a UR5-like arm holding a 4 cm cube above a table with 3–6 bowls, a
//! rapier physics check of where the released cube comes to rest, a scripted demonstrator
//! and a ray-cast camera. The public API speaks nalgebra (`f64`) and plain data only; the
//! rapier/parry/glam types stay private, and nothing here knows about tensors.
//!
//! # Units and frames
//!
//! Metres, radians, seconds, kilograms throughout. There is one world frame, the **robot
//! base frame**: origin at the centre of the robot's base on the table top, **z up**, **x
//! forward** (towards the bowls), y to the robot's left. The table top is the plane
//! `z = 0`, spanning [`TABLE_X`] × [`TABLE_Y`]. Gravity is [`GRAVITY`] along −z.
//!
//! The **TCP** (tool centre point, link [`TCP_LINK`]) is the centre of the held cube,
//! 0.065 m beyond the flange along the flange z axis; the TCP z axis points out of the tool
//! (down, when the tool points down) and its x axis is the finger-opening direction.
//! [`tool_down`]`(yaw)` is the tool-down orientation `Rz(yaw)·Rx(π)`.
//!
//! # The robot
//!
//! `assets/robots/ur5.urdf` (embedded; [`Robot::ur5`]) is written by hand from the
//! published UR5 DH table (d1 0.089159, a2 −0.425, a3 −0.39225, d4 0.10915, d5 0.09465,
//! d6 0.0823 m), with the base turned by π about z as in ROS so that q = 0 stretches the
//! arm along +x; joint limits ±2π except the elbow (±π). [`Robot`] parses any URDF with
//! six revolute joints on the path from the root to a `tcp` link (plus fixed joints, and
//! prismatic gripper fingers hanging off the chain) into its own chain on nalgebra:
//! forward kinematics [`Robot::fk`], the geometric Jacobian, and damped-least-squares IK
//! ([`Robot::ik`], Levenberg–Marquardt damping, clamped to the limits, with deterministic
//! restarts; [`Robot::ik_local`] without restarts keeps the seed's branch). IK succeeds
//! below [`IK_POSITION_TOLERANCE`] (0.1 mm) and [`IK_ORIENTATION_TOLERANCE`] (1 mrad).
//! [`HOME_JOINTS`] puts the TCP at (0.45, 0, 0.33), tool down.
//!
//! # Trajectories
//!
//! A trajectory is `T` rows of 7 `f32` channels sampled every `dt` seconds: 6 joint angles
//! (radians) and the gripper (1.0 = closed on the cube, 0.0 = open; the fingers slide
//! linearly in between). The demonstrator's defaults are **T = 200, dt = 0.025 s** (5 s).
//!
//! # Bowls and scenes
//!
//! 20 kinds = [`Size`] {small, large} × [`Shape`] {round, square} × [`Color`] {red, green,
//! blue, yellow, pink}. Bounding-box edge [`SMALL_BOWL_EDGE`] = 12.5 cm /
//! [`LARGE_BOWL_EDGE`] = 17.5 cm, wall height [`SMALL_BOWL_HEIGHT`] = 5 cm /
//! [`LARGE_BOWL_HEIGHT`] = 6 cm, walls [`BOWL_WALL`] = 1 cm thick, floor [`BOWL_FLOOR`] =
//! 6 mm. Round bowls are a ring of [`ROUND_BOWL_SEGMENTS`] = 24 wall boxes around a
//! cylindrical floor; square bowls have four walls and are placed at a random yaw. A bowl's
//! *interior* (where a resting cube counts as landed) is inside the inner walls and below
//! the rim ([`Bowl::interior_contains`]).
//!
//! Scene sampling ([`sample_scene`], deterministic in the seed, ChaCha8):
//! * the bowl count is uniform in [`SceneSpec::bowls`] (default 3–5; 6 for the special
//!   evaluation condition, [`SceneSpec::six_bowls`]), all kinds distinct;
//! * centres uniform in the **placement region** x ∈ [`PLACEMENT_X`] = [0.22, 0.68],
//!   y ∈ [`PLACEMENT_Y`] = [−0.32, 0.32] (in front of the robot, well inside its reach), footprints at
//!   least [`MIN_BOWL_GAP`] = 2 cm apart (exact disc/square distances, rejection sampling);
//! * with a [`Condition`] F the target is the only bowl with its F value and a "twin" bowl
//!   matches it in the other two features ([`condition_holds`]); without one the kinds are a
//!   uniform random set and the target is uniform among them;
//! * [`sample_invalid_scene`] adds a kind absent from the scene (a near miss of the target);
//! * the arm starts at [`HOME_JOINTS`] plus uniform noise of ±[`START_JOINT_NOISE`] = 0.1 rad
//!   per joint.
//!
//! Dataset generation and evaluation keep only scenes the scripted demonstrator solves:
//! [`first_solvable_scene`] samples attempt after attempt (at most [`MAX_SCENE_ATTEMPTS`] =
//! 64) and moves on exactly on the errors [`SimError::is_resample`] names.
//!
//! # Physics
//!
//! [`execute`] rejects (never clamps) malformed trajectories with a [`Failure`] reason, and
//! otherwise simulates in rapier at [`PHYSICS_DT`] = 1/240 s from the release (the first
//! sample with gripper < [`RELEASE_THRESHOLD`] = 0.5): the cube (edge [`CUBE_EDGE`] = 4 cm,
//! mass [`CUBE_MASS`] = 40 g, CCD on) starts at the TCP with the TCP's velocity; arm links
//! are kinematic bodies (cylinders and boxes from the URDF) that follow the trajectory and
//! collide only with the cube; friction [`FRICTION`] = 0.6, restitution [`RESTITUTION`] =
//! 0.1 everywhere. The episode ends when the cube has been slower than
//! [`REST_LINEAR_SPEED`] = 1 cm/s and [`REST_ANGULAR_SPEED`] = 0.2 rad/s for
//! [`REST_DURATION`] = 0.2 s, falls off the table, or [`MAX_SETTLE_TIME`] = 4 s pass. A
//! scripted episode simulates 0.2–0.8 s after release and takes about 1.5 ms (release build).
//!
//! [`World`] is the same episode one control step at a time, for closed-loop policies:
//! [`World::step`] commands the next joint-position target (7 channels; a bad one is an
//! error, not a clamp), observations are the joints, the cube pose, the [`Phase`] (holding,
//! released, ended) and the [`Contacts`] of the released cube, [`World::render`] draws the
//! current state, and [`World::finish`] judges it. [`execute`] is a loop over `step` and
//! `finish`.
//!
//! # Camera
//!
//! [`render`] ray-casts the parry shapes of the bowls (the arm and cube are **not** drawn;
//! [`World::render`] draws them too, at their current poses) and the table plane, one ray
//! per pixel, Lambertian shading. The default
//! [`CameraConfig`] is the training camera: **128 × 128 px**, pinhole 1.2 m above
//! (0.45, 0, 0) looking straight down, 40° field of view, image up = +x, image right = −y.
//! It frames 0.87 m × 0.87 m of the table (6.8 mm/px): a small bowl spans ~18 px, a large
//! one ~26 px. Rendering takes about 2 ms. [`project`] maps base-frame points to pixels and
//! [`draw_marker`] marks them for reports; [`save_png`] writes PNG.
//!
//! # Example
//!
//! ```
//! use mpn_sim::*;
//! let robot = Robot::ur5()?;
//! let scene = sample_scene(7, &SceneSpec::conditioned(Condition::Color))?;
//! let demo = demonstrate(&robot, &scene, &DemoConfig::default())?;
//! let outcome = execute(&robot, &scene, &demo.joints, demo.dt);
//! assert!(outcome.success);
//! let image = render(&scene, &CameraConfig::default());
//! assert_eq!(image.dimensions(), (128, 128));
//! # Ok::<(), SimError>(())
//! ```

mod camera;
mod convert;
mod demo;
mod error;
mod kinds;
mod outcome;
mod physics;
mod robot;
mod scene;
mod solvable;
mod world;

pub use camera::{
    draw_marker, mark_point, pixels_per_metre, project, render, save_png, to_hwc, CameraConfig,
    Marker, ARM_RGB, BACKGROUND_RGB, CUBE_RGB, TABLE_RGB,
};
pub use demo::{demo_waypoints, demonstrate, grasp_yaw, min_jerk, DemoConfig, Demonstration};
pub use error::SimError;
pub use kinds::{BowlKind, Color, Condition, Shape, Size};
pub use outcome::{
    Failure, Outcome, CUBE_EDGE, CUBE_MASS, DT_RANGE, FRICTION, GRAVITY, JOINT_LIMIT_SLACK,
    MAX_SETTLE_TIME, MAX_TRAJECTORY_STEPS, MIN_TRAJECTORY_STEPS, PHYSICS_DT, RELEASE_THRESHOLD,
    RESTITUTION, REST_ANGULAR_SPEED, REST_DURATION, REST_LINEAR_SPEED, TABLE_X, TABLE_Y,
};
pub use physics::{execute, execute_flat, validate_trajectory};
pub use robot::{
    tool_down, ArmJoint, LinkShape, PlacedCollider, Robot, HOME_JOINTS, IK_ORIENTATION_TOLERANCE,
    IK_POSITION_TOLERANCE, TCP_LINK, UR5_URDF,
};
pub use scene::{
    condition_holds, sample_invalid_scene, sample_scene, Bowl, Scene, SceneSpec, BOWL_FLOOR,
    BOWL_WALL, MAX_BOWLS, MIN_BOWL_GAP, PLACEMENT_X, PLACEMENT_Y,
};
pub use solvable::{first_solvable_scene, SolvedScene, MAX_SCENE_ATTEMPTS};
pub use world::{Contacts, Phase, World};

/// Bounding-box edge of a small bowl, metres.
pub const SMALL_BOWL_EDGE: f64 = 0.125;
/// Bounding-box edge of a large bowl, metres.
pub const LARGE_BOWL_EDGE: f64 = 0.175;
/// Wall height of a small bowl, metres.
pub const SMALL_BOWL_HEIGHT: f64 = 0.05;
/// Wall height of a large bowl, metres.
pub const LARGE_BOWL_HEIGHT: f64 = 0.06;
/// Number of wall segments of a round bowl.
pub const ROUND_BOWL_SEGMENTS: usize = 24;
/// Per-joint half-width of the uniform start-state noise around [`HOME_JOINTS`], radians.
pub const START_JOINT_NOISE: f64 = 0.1;
