//! `mpn.MpnPolicy`: a trained checkpoint (`mpn_train::MpnPolicy`) as a Python policy.

use std::path::PathBuf;

use mpn_eval::{Action, Observation, Policy};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{array, shaped, to_python};
use crate::errors::{guard, invalid, train};

/// A trained MPN loaded from a checkpoint directory (`config.json` + `model.safetensors`).
///
/// Calling it with an observation dict (`image` uint8 (H, W, 3), `instruction` str,
/// `joints` (7,) or (6,)) returns `{"trajectory": (T, 7) float32, "goal": (7,), "dt",
/// "unknown_words", "corrected_words", "dropped_words"}` plus `goal_samples`
/// (mc_samples, 7) when `mc_samples > 0` (or the observation asks with
/// `obs["mc_samples"]`). `act_batch` and `sample_goals` take lists of observations, as
/// `mpn.evaluate` uses them.
#[pyclass(module = "mpn._mpn", name = "MpnPolicy", frozen)]
pub struct PyMpnPolicy {
    pub(crate) inner: mpn_train::MpnPolicy,
    pub(crate) mc_samples: usize,
}

/// An observation dict's parts, owned.
struct OwnedObs {
    image: Vec<u8>,
    sentence: String,
    start_joints: [f64; 6],
}

impl OwnedObs {
    fn view(&self) -> Observation<'_> {
        Observation {
            image: &self.image,
            sentence: &self.sentence,
            start_joints: self.start_joints,
        }
    }
}

fn owned_obs(obj: &Bound<'_, PyAny>, (h, w): (usize, usize)) -> PyResult<OwnedObs> {
    let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
        obj.get_item(key)
            .map_err(|_| invalid("observation", format!("missing `{key}`")))
    };
    let image = shaped(
        &get("image")?,
        "observation.image",
        &[Some(h), Some(w), Some(3)],
    )?;
    if image.data.iter().any(|v| !(0.0..=255.0).contains(v)) {
        return Err(invalid(
            "observation.image",
            "values must be in 0..=255 (uint8)",
        ));
    }
    let sentence: String = get("instruction")?
        .extract()
        .map_err(|e| invalid("observation.instruction", format!("expected str: {e}")))?;
    let joints = crate::convert::float_array(&get("joints")?, "observation.joints")?;
    if joints.shape != [7] && joints.shape != [6] {
        return Err(invalid(
            "observation.joints",
            format!("expected shape (7,) or (6,), got {:?}", joints.shape),
        ));
    }
    if joints.data.iter().any(|v| !v.is_finite()) {
        return Err(invalid("observation.joints", "values must be finite"));
    }
    Ok(OwnedObs {
        image: image.data.iter().map(|&v| v as u8).collect(),
        sentence,
        start_joints: std::array::from_fn(|i| joints.data[i]),
    })
}

fn rows_array<'py>(py: Python<'py>, rows: &[[f32; 7]]) -> PyResult<Bound<'py, PyAny>> {
    array(
        py,
        rows.iter().flatten().copied().collect(),
        &[rows.len(), 7],
    )
}

impl PyMpnPolicy {
    fn obs_list(&self, observations: &Bound<'_, PyAny>) -> PyResult<Vec<OwnedObs>> {
        let size = self.inner.image_size();
        observations
            .try_iter()
            .map_err(|_| invalid("observations", "expected a list of observation dicts"))?
            .map(|o| owned_obs(&o?, size))
            .collect()
    }

    fn action_dict<'py>(&self, py: Python<'py>, a: &Action) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("trajectory", rows_array(py, &a.trajectory)?)?;
        d.set_item("goal", array(py, a.goal.to_vec(), &[7])?)?;
        d.set_item("dt", a.dt)?;
        d.set_item("unknown_words", &a.unknown_words)?;
        d.set_item("corrected_words", to_python(py, &a.corrected_words)?)?;
        d.set_item("dropped_words", &a.dropped_words)?;
        Ok(d)
    }

    fn actions(&self, py: Python<'_>, obs: &[OwnedObs]) -> PyResult<Vec<Action>> {
        let views: Vec<Observation<'_>> = obs.iter().map(OwnedObs::view).collect();
        py.detach(|| guard(|| self.inner.actions(&views).map_err(train)))
    }

    fn goals(
        &self,
        py: Python<'_>,
        obs: &[OwnedObs],
        passes: usize,
    ) -> PyResult<Vec<Vec<[f32; 7]>>> {
        let views: Vec<Observation<'_>> = obs.iter().map(OwnedObs::view).collect();
        py.detach(|| guard(|| self.inner.mc_goals(&views, passes).map_err(train)))
    }
}

#[pymethods]
impl PyMpnPolicy {
    /// Loads the checkpoint in `dir` onto the CPU. `mc_samples`: stochastic passes whose
    /// goals `__call__` adds as `goal_samples` (0: none), and the default of
    /// `mpn.evaluate`'s uncertainty test for this policy.
    #[staticmethod]
    #[pyo3(signature = (dir, mc_samples = 30))]
    fn load(py: Python<'_>, dir: PathBuf, mc_samples: usize) -> PyResult<Self> {
        let inner = py.detach(|| guard(|| mpn_train::MpnPolicy::load(&dir).map_err(train)))?;
        Ok(PyMpnPolicy { inner, mc_samples })
    }

    /// Stochastic passes per uncertainty observation (`mpn.evaluate`'s default for it).
    #[getter]
    fn mc_samples(&self) -> usize {
        self.mc_samples
    }

    /// Image size (height, width) the network expects.
    #[getter]
    fn image_size(&self) -> (usize, usize) {
        self.inner.image_size()
    }

    /// Sample period of the trajectories, seconds.
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.config().model.dmp.dt
    }

    /// The checkpoint directory.
    #[getter]
    fn dir(&self) -> PathBuf {
        self.inner.dir().to_path_buf()
    }

    /// The camera of the training data, as a dict (`mpn_sim::CameraConfig`).
    #[getter]
    fn camera<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.inner.camera())
    }

    /// The calibrated goal-spread threshold, if the checkpoint has one.
    #[getter]
    fn spread_threshold(&self) -> Option<f64> {
        self.inner.spread_threshold()
    }

    /// The action for one observation (see the class docs).
    fn __call__<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let o = owned_obs(obs, self.inner.image_size())?;
        let passes = match obs.get_item("mc_samples") {
            Ok(k) => k
                .extract::<usize>()
                .map_err(|e| invalid("observation.mc_samples", e))?,
            Err(_) => self.mc_samples,
        };
        let one = std::slice::from_ref(&o);
        let a = self.actions(py, one)?;
        let d = self.action_dict(py, &a[0])?;
        if passes > 0 {
            let g = self.goals(py, one, passes)?;
            d.set_item("goal_samples", rows_array(py, &g[0])?)?;
        }
        Ok(d)
    }

    /// Actions for a list of observations (one network pass for the batch).
    fn act_batch<'py>(
        &self,
        py: Python<'py>,
        observations: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyList>> {
        let obs = self.obs_list(observations)?;
        let actions = self.actions(py, &obs)?;
        let dicts: Vec<_> = actions
            .iter()
            .map(|a| self.action_dict(py, a))
            .collect::<PyResult<_>>()?;
        PyList::new(py, dicts)
    }

    /// Goals of `passes` MC-dropout passes per observation: float32 (N, passes, 7).
    /// Reseeded on every call, so the same observations give the same samples.
    fn sample_goals<'py>(
        &self,
        py: Python<'py>,
        observations: &Bound<'py, PyAny>,
        passes: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        let obs = self.obs_list(observations)?;
        let goals = self.goals(py, &obs, passes)?;
        let flat: Vec<f32> = goals.iter().flatten().flatten().copied().collect();
        array(py, flat, &[obs.len(), passes, 7])
    }

    fn __repr__(&self) -> String {
        format!(
            "MpnPolicy.load({:?}, mc_samples={})",
            self.inner.dir().display().to_string(),
            self.mc_samples
        )
    }
}
