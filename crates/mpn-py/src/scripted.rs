//! `mpn.ScriptedPolicy`: the scripted demonstrator (`mpn_sim::demonstrate`) as a policy.
//!
//! The demonstrator needs the scene, which an observation does not carry. In the env it
//! takes the scene from `info["scene"]`; in `mpn.evaluate` it is special-cased on the
//! Rust side: the demonstrations of every scenario the evaluation will run (the ones
//! `mpn_eval::scenario` proved the scene solvable with) are looked up by the episode's
//! start joints, which identify the scene.

use std::collections::HashMap;

use mpn_eval::{scenario, uncertainty_scenario_in, Action, EvalOptions, Observation, Policy};
use mpn_sim::{demonstrate, DemoConfig, Demonstration, Robot};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

use crate::convert::{array, scene_from_python};
use crate::errors::{eval, guard, invalid, sim};

/// The scripted demonstrator. `policy(obs, scene=info["scene"])` (or an observation dict
/// holding `"scene"`) returns `{"trajectory": (T, 7) float32, "goal": (7,), "dt"}`.
/// Passed to `mpn.evaluate` it replays the demonstration of each evaluation scene.
#[pyclass(module = "mpn._mpn", name = "ScriptedPolicy", frozen)]
#[derive(Default)]
pub struct PyScriptedPolicy {}

/// Demonstration rows → the action dict.
pub fn demo_dict<'py>(py: Python<'py>, d: &Demonstration) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    let flat: Vec<f32> = d.joints.iter().flatten().copied().collect();
    out.set_item("trajectory", array(py, flat, &[d.joints.len(), 7])?)?;
    let goal = d.joints.last().copied().unwrap_or([0.0; 7]);
    out.set_item("goal", array(py, goal.to_vec(), &[7])?)?;
    out.set_item("dt", d.dt)?;
    Ok(out)
}

#[pymethods]
impl PyScriptedPolicy {
    /// The scripted demonstrator with the evaluation's demo settings.
    #[new]
    fn new() -> Self {
        PyScriptedPolicy {}
    }

    /// The demonstration for `scene` (a scene dict, as `info["scene"]`), or for
    /// `obs["scene"]` when `scene` is not given.
    #[pyo3(signature = (obs = None, scene = None))]
    fn __call__<'py>(
        &self,
        py: Python<'py>,
        obs: Option<&Bound<'py, PyAny>>,
        scene: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let from_obs = obs.and_then(|o| o.get_item("scene").ok());
        let scene = scene.cloned().or(from_obs).ok_or_else(|| {
            invalid(
                "scene",
                "the scripted demonstrator needs the scene: call policy(obs, scene=info[\"scene\"])",
            )
        })?;
        let scene = scene_from_python(&scene)?;
        let d = py.detach(|| {
            guard(|| {
                let robot = Robot::ur5().map_err(sim)?;
                demonstrate(&robot, &scene, &DemoConfig::default()).map_err(sim)
            })
        })?;
        demo_dict(py, &d)
    }

    fn __repr__(&self) -> &'static str {
        "ScriptedPolicy()"
    }
}

type Key = [u64; 6];

fn key(q: &[f64; 6]) -> Key {
    q.map(f64::to_bits)
}

/// The demonstrations of every scenario `opts` runs, by start joints.
pub struct ScriptedOracle {
    size: (usize, usize),
    table: HashMap<Key, Demonstration>,
}

impl ScriptedOracle {
    /// Builds the table for `opts` (conditions × episodes, then the uncertainty scenes).
    pub fn new(opts: &EvalOptions) -> PyResult<Self> {
        let robot = Robot::ur5().map_err(sim)?;
        let mut jobs: Vec<(Option<mpn_eval::EvalCondition>, u64)> = Vec::new();
        for &c in &opts.conditions {
            jobs.extend((0..opts.episodes as u64).map(|i| (Some(c), i)));
        }
        let m = if opts.mc_samples == 0 {
            0
        } else {
            opts.uncertainty_scene_count()
        };
        jobs.extend((0..m as u64).map(|i| (None, i)));
        let table = jobs
            .par_iter()
            .map(|&(c, i)| {
                let (scene, demo) = match c {
                    Some(c) => {
                        let s = scenario(c, opts.seed, i, &opts.demo, &robot)?;
                        (s.scene, s.demo)
                    }
                    None => {
                        let s = uncertainty_scenario_in(
                            opts.uncertainty_tag,
                            opts.seed,
                            i,
                            &opts.demo,
                            &robot,
                        )?;
                        (s.scene, s.demo)
                    }
                };
                Ok((key(&scene.start_joints), demo))
            })
            .collect::<mpn_eval::Result<_>>()
            .map_err(eval)?;
        Ok(ScriptedOracle {
            size: (opts.camera.height as usize, opts.camera.width as usize),
            table,
        })
    }

    fn demo(&self, o: &Observation<'_>) -> mpn_eval::Result<&Demonstration> {
        self.table
            .get(&key(&o.start_joints))
            .ok_or_else(|| mpn_eval::EvalError::InvalidArgument {
                what: "policy",
                message: "the scripted demonstrator was asked about a scene it was not given"
                    .into(),
            })
    }
}

impl Policy for ScriptedOracle {
    fn image_size(&self) -> (usize, usize) {
        self.size
    }

    fn act(&self, obs: &[Observation<'_>]) -> mpn_eval::Result<Vec<Action>> {
        obs.iter()
            .map(|o| {
                let d = self.demo(o)?;
                Ok(Action {
                    goal: d.joints.last().copied().unwrap_or([0.0; 7]),
                    trajectory: d.joints.clone(),
                    dt: d.dt,
                    ..Action::default()
                })
            })
            .collect()
    }

    fn sample_goals(
        &self,
        obs: &[Observation<'_>],
        passes: usize,
    ) -> mpn_eval::Result<Vec<Vec<[f32; 7]>>> {
        obs.iter()
            .map(|o| {
                let g = self.demo(o)?.joints.last().copied().unwrap_or([0.0; 7]);
                Ok(vec![g; passes])
            })
            .collect()
    }
}
