//! The binning world: a UR5-like arm holding a cube over a table with bowls, a rapier
//! physics check of where the released cube comes to rest, a scripted demonstrator and a
//! ray-cast camera. The public API speaks nalgebra and plain data only.
//!
//! (Full description in the crate docs below; see `README` sections.)

mod camera;
mod convert;
mod demo;
mod error;
mod kinds;
mod physics;
mod robot;
mod scene;

pub use camera::{
    draw_marker, mark_point, pixels_per_metre, project, render, save_png, to_hwc, CameraConfig,
    Marker, BACKGROUND_RGB, TABLE_RGB,
};
pub use demo::{demo_waypoints, demonstrate, grasp_yaw, min_jerk, DemoConfig, Demonstration};
pub use error::SimError;
pub use kinds::{BowlKind, Color, Condition, Shape, Size};
pub use physics::{
    execute, execute_flat, validate_trajectory, Failure, Outcome, World, CUBE_EDGE, CUBE_MASS,
    DT_RANGE, FRICTION, GRAVITY, JOINT_LIMIT_SLACK, MAX_SETTLE_TIME, MAX_TRAJECTORY_STEPS,
    MIN_TRAJECTORY_STEPS, PHYSICS_DT, RELEASE_THRESHOLD, RESTITUTION, REST_ANGULAR_SPEED,
    REST_DURATION, REST_LINEAR_SPEED, TABLE_X, TABLE_Y,
};
pub use robot::{
    tool_down, ArmJoint, LinkShape, PlacedCollider, Robot, HOME_JOINTS, IK_ORIENTATION_TOLERANCE,
    IK_POSITION_TOLERANCE, TCP_LINK, UR5_URDF,
};
pub use scene::{
    condition_holds, sample_invalid_scene, sample_scene, Bowl, Scene, SceneSpec, BOWL_FLOOR,
    BOWL_WALL, MAX_BOWLS, MIN_BOWL_GAP, PLACEMENT_X, PLACEMENT_Y,
};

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
