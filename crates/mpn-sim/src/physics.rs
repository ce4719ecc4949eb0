//! Executing a 7-channel joint trajectory: [`execute`], a loop over the steppable
//! [`World`] judged by the rules of [`crate::outcome`].

use crate::outcome::{
    check_sample, dt_ok, judge, rejected, widen, Failure, Outcome, MAX_TRAJECTORY_STEPS,
    MIN_TRAJECTORY_STEPS,
};
use crate::world::World;
use crate::{Robot, Scene};

/// Checks a trajectory; `Err` is the rejection reason.
pub fn validate_trajectory(robot: &Robot, traj: &[[f32; 7]], dt: f64) -> Result<(), Failure> {
    if !(MIN_TRAJECTORY_STEPS..=MAX_TRAJECTORY_STEPS).contains(&traj.len()) {
        return Err(Failure::WrongLength { len: traj.len() });
    }
    if !dt_ok(dt) {
        return Err(Failure::InvalidDt { dt });
    }
    let limits = robot.joint_limits();
    for (step, row) in traj.iter().enumerate() {
        check_sample(&limits, &widen(row), step)?;
    }
    Ok(())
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
///
/// This is [`World::step`] for every sample (until the outcome is decided) and then
/// [`World::finish`].
///
/// [`RELEASE_THRESHOLD`]: crate::outcome::RELEASE_THRESHOLD
/// [`REST_DURATION`]: crate::outcome::REST_DURATION
/// [`MAX_SETTLE_TIME`]: crate::outcome::MAX_SETTLE_TIME
pub fn execute(robot: &Robot, scene: &Scene, traj: &[[f32; 7]], dt: f64) -> Outcome {
    if let Err(f) = validate_trajectory(robot, traj, dt) {
        return rejected(robot, scene, f);
    }
    let mut world = World::build(robot, scene, dt, false);
    for row in traj {
        if world.advance(widen(row)).is_ended() {
            break;
        }
    }
    world.finish()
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
    if channels != 7 || !data.len().is_multiple_of(7) {
        let start = robot.fk(&scene.start_joints).translation.vector;
        return judge(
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
