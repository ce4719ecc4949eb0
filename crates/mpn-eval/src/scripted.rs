//! The scripted demonstrator as a [`Policy`]: it replays the demonstration of each scene
//! it was given. An observation does not carry its scene, so scenes are recognised by
//! their start joints (sampled per scene, so they identify it).

use std::collections::HashMap;

use mpn_sim::{Demonstration, Robot};
use rayon::prelude::*;

use crate::evaluate::EvalOptions;
use crate::policy::{Action, Observation, Policy};
use crate::scenario::{scenario, uncertainty_scenario_in, EvalCondition};
use crate::Result;

type Key = [u64; 6];

fn key(q: &[f64; 6]) -> Key {
    q.map(f64::to_bits)
}

/// Replays scripted demonstrations, looked up by the observation's start joints; for a
/// scene it does not know it holds still with the cube in hand (the episode fails with
/// `never_released`). Its goal samples are the demonstration's last sample, `passes`
/// times (no spread).
pub struct ScriptedPolicy {
    size: (usize, usize),
    table: HashMap<Key, Demonstration>,
}

impl ScriptedPolicy {
    /// The demonstrations of `(start_joints, demonstration)` pairs, for images of `size`
    /// (height, width).
    pub fn with_scenes(
        size: (usize, usize),
        demos: impl IntoIterator<Item = ([f64; 6], Demonstration)>,
    ) -> Self {
        ScriptedPolicy {
            size,
            table: demos.into_iter().map(|(q, d)| (key(&q), d)).collect(),
        }
    }

    /// The demonstrations of every scene [`crate::evaluate`] runs with `opts`: the
    /// scenarios of each condition and the uncertainty scenes (the demonstrations the
    /// scenarios were proved solvable with).
    pub fn for_evaluation(opts: &EvalOptions) -> Result<Self> {
        let robot = Robot::ur5()?;
        let mut jobs: Vec<(Option<EvalCondition>, u64)> = Vec::new();
        for &c in &opts.conditions {
            jobs.extend((0..opts.episodes as u64).map(|i| (Some(c), i)));
        }
        let m = if opts.mc_samples == 0 {
            0
        } else {
            opts.uncertainty_scene_count()
        };
        jobs.extend((0..m as u64).map(|i| (None, i)));
        let demos = jobs
            .par_iter()
            .map(|&(c, i)| match c {
                Some(c) => {
                    let s = scenario(c, opts.seed, i, &opts.demo, &robot)?;
                    Ok((s.scene.start_joints, s.demo))
                }
                None => {
                    let tag = opts.uncertainty_tag;
                    let s = uncertainty_scenario_in(tag, opts.seed, i, &opts.demo, &robot)?;
                    Ok((s.scene.start_joints, s.demo))
                }
            })
            .collect::<Result<Vec<_>>>()?;
        let size = (opts.camera.height as usize, opts.camera.width as usize);
        Ok(Self::with_scenes(size, demos))
    }

    fn trajectory(&self, o: &Observation<'_>) -> (Vec<[f32; 7]>, f64) {
        match self.table.get(&key(&o.start_joints)) {
            Some(d) => (d.joints.clone(), d.dt),
            None => {
                let q = o.start_joints.map(|v| v as f32);
                let hold = [q[0], q[1], q[2], q[3], q[4], q[5], 1.0];
                (vec![hold; 10], mpn_sim::DemoConfig::default().dt)
            }
        }
    }
}

impl Policy for ScriptedPolicy {
    fn image_size(&self) -> (usize, usize) {
        self.size
    }

    fn act(&self, obs: &[Observation<'_>]) -> Result<Vec<Action>> {
        Ok(obs
            .iter()
            .map(|o| {
                let (trajectory, dt) = self.trajectory(o);
                Action {
                    goal: trajectory.last().copied().unwrap_or([0.0; 7]),
                    trajectory,
                    dt,
                    ..Action::default()
                }
            })
            .collect())
    }

    fn sample_goals(&self, obs: &[Observation<'_>], passes: usize) -> Result<Vec<Vec<[f32; 7]>>> {
        Ok(obs
            .iter()
            .map(|o| {
                let goal = self.trajectory(o).0.last().copied().unwrap_or([0.0; 7]);
                vec![goal; passes]
            })
            .collect())
    }
}
