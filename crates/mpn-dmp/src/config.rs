//! DMP configuration: sizes, time discretization and the dynamical-system constants.

use crate::{DmpError, Result};

/// Size and constants of a batched discrete DMP.
///
/// Build it with [`DmpConfig::new`], which fills in the defaults of Ijspeert et al. (2013),
/// then override fields as needed and let [`crate::Dmp::new`] validate it.
#[derive(Clone, Debug, PartialEq)]
pub struct DmpConfig {
    /// Degrees of freedom `D` (independent transformation systems sharing one phase).
    pub dofs: usize,
    /// Number of Gaussian basis functions `K` per DOF.
    pub basis: usize,
    /// Number of output samples `T` (the start state is sample 0).
    pub steps: usize,
    /// Integration step and sample spacing in seconds.
    pub dt: f64,
    /// Temporal scaling τ in seconds: the movement's nominal duration. Defaults to
    /// `(steps - 1) * dt`, so the phase reaches `x_end` at the last sample.
    pub tau: f64,
    /// Spring-damper gain α_z (default 25).
    pub alpha_z: f64,
    /// Spring gain β_z (default α_z / 4: critically damped).
    pub beta_z: f64,
    /// Canonical-system gain α_x, chosen so that `x(τ) = x_end` (default x_end = 0.01,
    /// α_x = ln 100 ≈ 4.605).
    pub alpha_x: f64,
    /// Overlap of neighbouring basis functions: basis `i` has standard deviation
    /// `overlap · |c_{i+1} − c_i|` in phase space (default 1.0).
    pub overlap: f64,
}

impl DmpConfig {
    /// Defaults for `dofs × basis` weights sampled at `steps` points spaced by `dt`.
    pub fn new(dofs: usize, basis: usize, steps: usize, dt: f64) -> Self {
        let alpha_z = 25.0;
        Self {
            dofs,
            basis,
            steps,
            dt,
            tau: steps.saturating_sub(1) as f64 * dt,
            alpha_z,
            beta_z: alpha_z / 4.0,
            alpha_x: -(0.01f64).ln(),
            overlap: 1.0,
        }
    }

    /// Same DMP (same τ, same basis), sampled for a different number of steps: useful to
    /// look past the nominal duration, e.g. to check convergence to the goal.
    pub fn with_steps(&self, steps: usize) -> Self {
        Self {
            steps,
            ..self.clone()
        }
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, value: String, reason| {
            Err(DmpError::InvalidConfig {
                field,
                value,
                reason,
            })
        };
        if self.dofs == 0 {
            return bad("dofs", "0".into(), "need at least one DOF");
        }
        if self.basis == 0 {
            return bad("basis", "0".into(), "need at least one basis function");
        }
        if self.steps < 2 {
            return bad(
                "steps",
                self.steps.to_string(),
                "need at least 2 steps (start and one more)",
            );
        }
        for (field, v) in [
            ("dt", self.dt),
            ("tau", self.tau),
            ("alpha_z", self.alpha_z),
            ("beta_z", self.beta_z),
            ("alpha_x", self.alpha_x),
            ("overlap", self.overlap),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v.to_string(), "must be finite and > 0");
            }
        }
        // The homogeneous semi-implicit Euler update of (y, z) has the 2×2 matrix
        // [[1 − κ²α_zβ_z, κ(1 − κα_z)], [−κα_zβ_z, 1 − κα_z]] (κ = dt/τ), with
        // det = 1 − κα_z and trace = 2 − κα_z − κ²α_zβ_z. Jury's test: both eigenvalues lie
        // strictly inside the unit circle iff |det| < 1 and |trace| < 1 + det.
        let k = self.dt / self.tau;
        let det = 1.0 - k * self.alpha_z;
        let trace = 2.0 - k * self.alpha_z - k * k * self.alpha_z * self.beta_z;
        if !(det.abs() < 1.0 && trace.abs() < 1.0 + det) {
            return bad(
                "dt",
                self.dt.to_string(),
                "the integration is unstable for this dt/tau with these alpha_z, beta_z",
            );
        }
        Ok(())
    }
}
