//! A Python callable as an [`mpn_eval::Policy`]: the evaluation runs with the GIL released
//! and takes it back only to call the policy.
//!
//! The policy is called as `policy.act_batch([obs, …])` when it has that method (one call
//! per evaluation batch), otherwise as `policy(obs)` once per observation. Goal samples
//! for the uncertainty test come from `policy.sample_goals([obs, …], passes)` (an array
//! (N, passes, 7)) when it has that method, otherwise from the `goal_samples` (passes, 7)
//! entry of the dict `policy(obs)` returns for an observation that carries
//! `obs["mc_samples"] = passes`. A Python exception inside the policy ends the
//! evaluation and is raised again, unchanged, by `evaluate`.

use std::sync::Mutex;

use mpn_data::Progress;
use mpn_eval::{Action, EvalError, Observation, Policy};
use pyo3::prelude::*;
use pyo3::types::PyList;

use crate::convert::{action_from_py, goal_samples, observation_dict, shaped};
use crate::errors::{invalid, PythonError};

/// A Python policy behind the [`Policy`] trait.
pub struct PyPolicy {
    callable: Py<PyAny>,
    image_size: (usize, usize),
    dt: f64,
}

impl PyPolicy {
    /// Wraps `callable` for images of `image_size` (H, W); bare-array actions get `dt`.
    pub fn new(callable: Py<PyAny>, image_size: (usize, usize), dt: f64) -> Self {
        PyPolicy {
            callable,
            image_size,
            dt,
        }
    }

    /// Whether `callable` offers batched goal samples.
    pub fn has_sample_goals(callable: &Bound<'_, PyAny>) -> PyResult<bool> {
        callable.hasattr("sample_goals")
    }

    fn observations<'py>(
        &self,
        py: Python<'py>,
        obs: &[Observation<'_>],
    ) -> PyResult<Vec<Bound<'py, pyo3::types::PyDict>>> {
        obs.iter()
            .map(|o| observation_dict(py, o, self.image_size))
            .collect()
    }

    fn act_py(&self, py: Python<'_>, obs: &[Observation<'_>]) -> PyResult<Vec<Action>> {
        let policy = self.callable.bind(py);
        let dicts = self.observations(py, obs)?;
        if let Some(batch) = policy.getattr_opt("act_batch")? {
            let out = batch.call1((PyList::new(py, &dicts)?,))?;
            let items: Vec<Bound<'_, PyAny>> = out
                .try_iter()
                .map_err(|_| invalid("act_batch", "must return a list of actions"))?
                .collect::<PyResult<_>>()?;
            if items.len() != obs.len() {
                return Err(invalid(
                    "act_batch",
                    format!(
                        "returned {} actions for {} observations",
                        items.len(),
                        obs.len()
                    ),
                ));
            }
            return items.iter().map(|a| action_from_py(a, self.dt)).collect();
        }
        dicts
            .iter()
            .map(|d| action_from_py(&policy.call1((d,))?, self.dt))
            .collect()
    }

    fn goals_py(
        &self,
        py: Python<'_>,
        obs: &[Observation<'_>],
        passes: usize,
    ) -> PyResult<Vec<Vec<[f32; 7]>>> {
        let policy = self.callable.bind(py);
        let dicts = self.observations(py, obs)?;
        if let Some(f) = policy.getattr_opt("sample_goals")? {
            let out = f.call1((PyList::new(py, &dicts)?, passes))?;
            let a = shaped(
                &out,
                "sample_goals",
                &[Some(obs.len()), Some(passes), Some(7)],
            )?;
            let per = passes * 7;
            return Ok((0..obs.len())
                .map(|i| {
                    a.data[i * per..(i + 1) * per]
                        .chunks_exact(7)
                        .map(|c| std::array::from_fn(|j| c[j] as f32))
                        .collect()
                })
                .collect());
        }
        dicts
            .iter()
            .map(|d| {
                d.set_item("mc_samples", passes)?;
                let out = policy.call1((d,))?;
                let samples = out
                    .cast::<pyo3::types::PyDict>()
                    .ok()
                    .and_then(|d| d.get_item("goal_samples").ok().flatten())
                    .ok_or_else(|| {
                        invalid(
                            "policy",
                            "mc_samples > 0 needs goal samples: give the policy a \
                             `sample_goals(observations, passes)` method or return a dict \
                             with `goal_samples` (passes, 7) when obs[\"mc_samples\"] is set \
                             (or pass mc_samples=0)",
                        )
                    })?;
                goal_samples(&samples, passes)
            })
            .collect()
    }
}

fn policy_err(e: PyErr) -> EvalError {
    EvalError::policy(PythonError(e))
}

impl Policy for PyPolicy {
    fn image_size(&self) -> (usize, usize) {
        self.image_size
    }

    fn act(&self, obs: &[Observation<'_>]) -> mpn_eval::Result<Vec<Action>> {
        Python::attach(|py| self.act_py(py, obs)).map_err(policy_err)
    }

    fn sample_goals(
        &self,
        obs: &[Observation<'_>],
        passes: usize,
    ) -> mpn_eval::Result<Vec<Vec<[f32; 7]>>> {
        Python::attach(|py| self.goals_py(py, obs, passes)).map_err(policy_err)
    }
}

/// Progress that asks for a stop when Python has a pending signal (Ctrl-C), keeping the
/// `KeyboardInterrupt` to raise once the evaluation has stopped at its batch boundary.
#[derive(Default)]
pub struct SignalProgress {
    pending: Mutex<Option<PyErr>>,
}

impl SignalProgress {
    /// The interrupt that stopped the job, if any.
    pub fn take(&self) -> Option<PyErr> {
        self.pending.lock().ok().and_then(|mut p| p.take())
    }
}

impl Progress for SignalProgress {
    fn stop_requested(&self) -> bool {
        match Python::attach(|py| py.check_signals()) {
            Ok(()) => false,
            Err(e) => {
                if let Ok(mut p) = self.pending.lock() {
                    *p = Some(e);
                }
                true
            }
        }
    }
}
