//! `mpn.ScriptedPolicy`: the scripted demonstrator (`mpn_sim::demonstrate`) as a policy.
//!
//! The demonstrator needs the scene, which an observation does not carry. In the env it
//! takes the scene from `info["scene"]`; in `mpn.evaluate` it is special-cased on the
//! Rust side as [`mpn_eval::ScriptedPolicy::for_evaluation`]: the demonstrations of every
//! scenario the evaluation runs, looked up by the episode's start joints.

use mpn_sim::{demonstrate, DemoConfig, Demonstration, Robot};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{array, scene_from_python};
use crate::errors::{guard, invalid, sim};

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
