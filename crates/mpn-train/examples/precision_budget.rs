//! Where a policy's target error comes from: along the chain bowl centre ← demonstrated
//! goal ← predicted goal ← TCP at release ← resting cube, the plan-view distance each link
//! adds, over evaluation scenes. The landing term of training acts on the predicted goal
//! only; this says how much of the error is left elsewhere (release timing, the drop).
//!
//! `cargo run --release -p mpn-train --example precision_budget -- CHECKPOINT [EPISODES]
//! [CONDITION] [SEED]` prints one JSON object of mean distances in centimetres;
//! CHECKPOINT `scripted` measures the demonstrations themselves.

use std::path::PathBuf;

use anyhow::Context;
use mpn_eval::{scenario, EvalCondition, Observation};
use mpn_sim::{execute, render, DemoConfig, Robot};
use mpn_train::MpnPolicy;

/// Plan-view TCP position of six joint angles.
fn tcp_xy(robot: &Robot, q: &[f32]) -> [f64; 2] {
    let q: [f64; 6] = std::array::from_fn(|i| q[i] as f64);
    let p = robot.fk(&q).translation.vector;
    [p.x, p.y]
}

fn dist_cm(a: [f64; 2], b: [f64; 2]) -> f64 {
    100.0 * (a[0] - b[0]).hypot(a[1] - b[1])
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let ckpt = PathBuf::from(
        args.next()
            .context("usage: CHECKPOINT [EPISODES] [CONDITION] [SEED]")?,
    );
    let n: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(200);
    let cond_name = args.next().unwrap_or_else(|| "color".into());
    let cond = EvalCondition::from_name(&cond_name)
        .with_context(|| format!("unknown condition {cond_name:?}"))?;
    let seed: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(0);
    let policy = match ckpt.to_str() {
        Some("scripted") => None,
        _ => Some(MpnPolicy::load(&ckpt)?),
    };
    let camera = policy.as_ref().map(|p| p.camera()).unwrap_or_default();
    let robot = Robot::ur5()?;
    let demo_cfg = DemoConfig::default();
    // Sums of: demo goal → centre, predicted goal → demo goal, predicted goal → centre,
    // release TCP → predicted goal, release TCP → centre, cube → release TCP, cube → centre.
    let mut sums = [0.0f64; 7];
    let (mut released, mut successes) = (0u64, 0u64);
    for index in 0..n {
        let s = scenario(cond, seed, index, &demo_cfg, &robot)?;
        let image = render(&s.scene, &camera).into_raw();
        let obs = Observation {
            image: &image,
            sentence: &s.instruction.text,
            start_joints: s.scene.start_joints,
        };
        let demo_goal_q = *s.demo.joints.last().context("an empty demonstration")?;
        let (goal_q, trajectory, dt) = match &policy {
            Some(p) => {
                let a = p.actions(&[obs])?.remove(0);
                (a.goal, a.trajectory, a.dt)
            }
            None => (demo_goal_q, s.demo.joints.clone(), s.demo.dt),
        };
        let bowl = s.scene.target_bowl();
        let centre = [bowl.x, bowl.y];
        let demo_goal = tcp_xy(&robot, &demo_goal_q);
        let goal = tcp_xy(&robot, &goal_q);
        let out = execute(&robot, &s.scene, &trajectory, dt);
        successes += out.success as u64;
        let landing = [out.landing[0], out.landing[1]];
        sums[0] += dist_cm(demo_goal, centre);
        sums[1] += dist_cm(goal, demo_goal);
        sums[2] += dist_cm(goal, centre);
        sums[6] += out.target_error_cm;
        if let Some(t) = out.release_time {
            let k = ((t / dt).round() as usize).min(trajectory.len() - 1);
            let release = tcp_xy(&robot, &trajectory[k]);
            sums[3] += dist_cm(release, goal);
            sums[4] += dist_cm(release, centre);
            sums[5] += dist_cm(landing, release);
            released += 1;
        }
    }
    let (nf, rf) = (n as f64, released.max(1) as f64);
    println!(
        "{}",
        serde_json::json!({
            "checkpoint": ckpt, "condition": cond_name, "seed": seed, "episodes": n,
            "success_rate": successes as f64 / nf, "released": released,
            "demo_goal_to_centre_cm": sums[0] / nf,
            "goal_to_demo_goal_cm": sums[1] / nf,
            "goal_to_centre_cm": sums[2] / nf,
            "release_tcp_to_goal_cm": sums[3] / rf,
            "release_tcp_to_centre_cm": sums[4] / rf,
            "cube_to_release_tcp_cm": sums[5] / rf,
            "cube_to_centre_cm": sums[6] / nf,
        })
    );
    Ok(())
}
