//! `mpn.Dmp`: `mpn_dmp::Dmp` on numpy arrays, in f64 on the CPU — batched rollout, its
//! vector-Jacobian product (for the torch wrapper) and fitting.

use candle_core::{DType, Device, Tensor, Var};
use mpn_dmp::{Dmp, DmpConfig, DmpParams};
use pyo3::prelude::*;

use crate::convert::{array, shaped, FloatArray};
use crate::errors::{dmp, guard};

/// A batched discrete DMP (Ijspeert et al. 2013) with `dofs` degrees of freedom, `basis`
/// Gaussian basis functions and `steps` samples `dt` seconds apart; the other constants
/// default as in `mpn_dmp::DmpConfig::new`.
#[pyclass(module = "mpn._mpn", name = "Dmp", frozen)]
pub struct PyDmp {
    dmp: Dmp,
}

fn candle(e: candle_core::Error) -> PyErr {
    dmp(mpn_dmp::DmpError::Candle(e))
}

fn tensor(a: &FloatArray) -> PyResult<Tensor> {
    Tensor::from_slice(&a.data, a.shape.as_slice(), &Device::Cpu).map_err(candle)
}

fn to_numpy<'py>(py: Python<'py>, t: &Tensor) -> PyResult<Bound<'py, PyAny>> {
    let shape = t.dims().to_vec();
    let data: Vec<f64> = t
        .flatten_all()
        .and_then(|f| f.to_dtype(DType::F64))
        .and_then(|f| f.to_vec1())
        .map_err(candle)?;
    array(py, data, &shape)
}

impl PyDmp {
    fn params(
        &self,
        y0: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
        weights: &Bound<'_, PyAny>,
    ) -> PyResult<(FloatArray, FloatArray, FloatArray)> {
        let c = self.dmp.config();
        let y0 = shaped(y0, "y0", &[None, Some(c.dofs)])?;
        let b = y0.shape[0];
        let goal = shaped(goal, "goal", &[Some(b), Some(c.dofs)])?;
        let weights = shaped(weights, "weights", &[Some(b), Some(c.dofs), Some(c.basis)])?;
        Ok((y0, goal, weights))
    }
}

#[pymethods]
impl PyDmp {
    /// Builds the DMP; invalid settings (an unstable `dt`/`tau`, zero sizes) are a
    /// `ValueError` naming the field.
    #[new]
    #[pyo3(signature = (dofs = 7, basis = 25, steps = 200, dt = 0.025, tau = None, alpha_z = None, beta_z = None, alpha_x = None, overlap = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        dofs: usize,
        basis: usize,
        steps: usize,
        dt: f64,
        tau: Option<f64>,
        alpha_z: Option<f64>,
        beta_z: Option<f64>,
        alpha_x: Option<f64>,
        overlap: Option<f64>,
    ) -> PyResult<Self> {
        let mut c = DmpConfig::new(dofs, basis, steps, dt);
        if let Some(a) = alpha_z {
            c.alpha_z = a;
            c.beta_z = a / 4.0;
        }
        c.tau = tau.unwrap_or(c.tau);
        c.beta_z = beta_z.unwrap_or(c.beta_z);
        c.alpha_x = alpha_x.unwrap_or(c.alpha_x);
        c.overlap = overlap.unwrap_or(c.overlap);
        let dmp = guard(|| Dmp::new(c, &Device::Cpu, DType::F64).map_err(dmp))?;
        Ok(PyDmp { dmp })
    }

    /// Degrees of freedom D.
    #[getter]
    fn dofs(&self) -> usize {
        self.dmp.config().dofs
    }

    /// Basis functions K per DOF.
    #[getter]
    fn basis(&self) -> usize {
        self.dmp.config().basis
    }

    /// Samples T per rollout.
    #[getter]
    fn steps(&self) -> usize {
        self.dmp.config().steps
    }

    /// Sample period, seconds.
    #[getter]
    fn dt(&self) -> f64 {
        self.dmp.config().dt
    }

    /// Positions (B, T, D) of the rollouts from `y0` (B, D) to `goal` (B, D) with forcing
    /// weights (B, D, K). Non-finite parameters are a `ValueError`.
    fn rollout<'py>(
        &self,
        py: Python<'py>,
        y0: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
        weights: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (y0, goal, weights) = self.params(y0, goal, weights)?;
        let out = py.detach(|| {
            guard(|| {
                let p = DmpParams::new(tensor(&y0)?, tensor(&goal)?, tensor(&weights)?);
                self.dmp.rollout(&p).map_err(dmp)
            })
        })?;
        to_numpy(py, &out)
    }

    /// The vector-Jacobian product of [`PyDmp::rollout`]: given `grad` (B, T, D) = dL/dy,
    /// returns (dL/dy0, dL/dgoal, dL/dweights).
    fn rollout_vjp<'py>(
        &self,
        py: Python<'py>,
        y0: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
        weights: &Bound<'py, PyAny>,
        grad: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let (y0, goal, weights) = self.params(y0, goal, weights)?;
        let c = self.dmp.config();
        let grad = shaped(
            grad,
            "grad",
            &[Some(y0.shape[0]), Some(c.steps), Some(c.dofs)],
        )?;
        let grads = py.detach(|| {
            guard(|| {
                let var = |a: &FloatArray| Var::from_tensor(&tensor(a)?).map_err(candle);
                let (vy, vg, vw) = (var(&y0)?, var(&goal)?, var(&weights)?);
                let p = DmpParams::new(
                    vy.as_tensor().clone(),
                    vg.as_tensor().clone(),
                    vw.as_tensor().clone(),
                );
                let pos = self.dmp.rollout(&p).map_err(dmp)?;
                // ⟨y, grad⟩ has gradient Jᵀ·grad with respect to every parameter.
                let inner = (pos * tensor(&grad)?)
                    .and_then(|t| t.sum_all())
                    .map_err(candle)?;
                let store = inner.backward().map_err(candle)?;
                let get = |v: &Var| match store.get(v.as_tensor()) {
                    Some(g) => Ok(g.clone()),
                    None => v.as_tensor().zeros_like().map_err(candle),
                };
                Ok((get(&vy)?, get(&vg)?, get(&vw)?))
            })
        })?;
        Ok((
            to_numpy(py, &grads.0)?,
            to_numpy(py, &grads.1)?,
            to_numpy(py, &grads.2)?,
        ))
    }

    /// Fits demonstrations (B, T, D) by ridge least squares on the rollout (`ridge` relative
    /// to the normal equations' mean diagonal): returns (y0, goal, weights).
    #[pyo3(signature = (demo, ridge = 1e-8))]
    fn fit<'py>(
        &self,
        py: Python<'py>,
        demo: &Bound<'py, PyAny>,
        ridge: f64,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let c = self.dmp.config();
        let demo = shaped(demo, "demo", &[None, Some(c.steps), Some(c.dofs)])?;
        let p = py.detach(|| guard(|| self.dmp.fit(&tensor(&demo)?, ridge).map_err(dmp)))?;
        Ok((
            to_numpy(py, &p.y0)?,
            to_numpy(py, &p.goal)?,
            to_numpy(py, &p.weights)?,
        ))
    }

    fn __repr__(&self) -> String {
        let c = self.dmp.config();
        format!(
            "Dmp(dofs={}, basis={}, steps={}, dt={})",
            c.dofs, c.basis, c.steps, c.dt
        )
    }
}
