//! The batched DMP: parameters, the two rollouts and fitting.

use candle_core::{DType, Device, Tensor};

use crate::fused::RolloutMse;
use crate::kernel::ApplyOperator;
use crate::operator::Operators;
use crate::{trajectory_mse, DmpConfig, DmpError, Result};

/// Batched DMP parameters: start `y0` (B, D), goal `goal` (B, D), weights (B, D, K).
///
/// Any of them may be a [`candle_core::Var`] or the output of a network: every rollout is
/// differentiable with respect to all three.
#[derive(Clone, Debug)]
pub struct DmpParams {
    /// Start positions, shape (B, D). The DMP starts at rest (zero velocity).
    pub y0: Tensor,
    /// Goal positions, shape (B, D).
    pub goal: Tensor,
    /// Forcing-term weights, shape (B, D, K).
    pub weights: Tensor,
}

impl DmpParams {
    /// Bundles parameters; shapes are checked against a configuration by every rollout.
    pub fn new(y0: Tensor, goal: Tensor, weights: Tensor) -> Self {
        Self { y0, goal, weights }
    }

    /// Batch size B.
    pub fn batch(&self) -> usize {
        self.y0.dims().first().copied().unwrap_or(0)
    }

    /// Checks that every tensor is finite (NaN/inf give [`DmpError::NonFinite`]).
    ///
    /// This reads the tensors back to the host; rollouts call it unless
    /// [`Dmp::set_check_finite`] turned it off.
    pub fn check_finite(&self) -> Result<()> {
        ensure_finite(&self.y0, "y0")?;
        ensure_finite(&self.goal, "goal")?;
        ensure_finite(&self.weights, "weights")
    }
}

/// Errors with [`DmpError::NonFinite`] naming `what` if `t` holds NaN or ±inf.
fn ensure_finite(t: &Tensor, what: &'static str) -> Result<()> {
    // x − x is 0 for finite x and NaN for NaN and ±inf; the sum keeps any NaN.
    let probe = t
        .sub(t)?
        .sum_all()?
        .to_dtype(DType::F64)?
        .to_scalar::<f64>()?;
    if probe.is_finite() {
        Ok(())
    } else {
        Err(DmpError::NonFinite { what })
    }
}

/// A DMP rollout: positions (B, T, D) and, when asked for, velocities (B, T, D).
#[derive(Clone, Debug)]
pub struct Rollout {
    /// Positions y_n, shape (B, T, D); sample 0 is `y0`.
    pub positions: Tensor,
    /// Velocities dy/dt at the same samples, shape (B, T, D), if requested.
    pub velocities: Option<Tensor>,
}

/// A batched discrete DMP for one [`DmpConfig`], with its operators precomputed on a device.
#[derive(Clone, Debug)]
pub struct Dmp {
    cfg: DmpConfig,
    host: Operators,
    /// Operators over twice the horizon, for fitting with a hold phase.
    fit_host: Operators,
    dtype: DType,
    /// (K + 2, T) position operator.
    position_op: Tensor,
    /// (K + 2, T) velocity operator.
    velocity_op: Tensor,
    /// The transposes (T, K + 2), contiguous, for the CPU kernel.
    position_op_t: Tensor,
    velocity_op_t: Tensor,
    /// (T, K) forcing basis Φ, for the step-wise integrator.
    forcing_basis: Tensor,
    check_finite: bool,
}

impl Dmp {
    /// Validates `cfg` and precomputes the phase, the basis and the rollout operators on
    /// `device` in `dtype` (f32 or f64). Cost: O(T²K) once, in f64 on the host.
    pub fn new(cfg: DmpConfig, device: &Device, dtype: DType) -> Result<Self> {
        cfg.validate()?;
        if !matches!(dtype, DType::F32 | DType::F64) {
            return Err(DmpError::DType {
                what: "Dmp::new",
                dtype,
            });
        }
        let host = Operators::new(&cfg);
        let (t, k) = (cfg.steps, cfg.basis);
        let tensor = |v: &[f64], rows: usize, cols: usize| -> Result<Tensor> {
            Ok(Tensor::from_slice(v, (rows, cols), device)?.to_dtype(dtype)?)
        };
        Ok(Self {
            position_op: tensor(&host.position, k + 2, t)?,
            velocity_op: tensor(&host.velocity, k + 2, t)?,
            position_op_t: tensor(&host.position, k + 2, t)?.t()?.contiguous()?,
            velocity_op_t: tensor(&host.velocity, k + 2, t)?.t()?.contiguous()?,
            forcing_basis: tensor(&host.forcing_basis, t, k)?,
            fit_host: Operators::new(&cfg.with_steps(2 * cfg.steps)),
            host,
            cfg,
            dtype,
            check_finite: true,
        })
    }

    /// The configuration this DMP was built for.
    pub fn config(&self) -> &DmpConfig {
        &self.cfg
    }

    /// Turns the host-side finiteness check of parameters on or off (on by default).
    /// Turn it off in hot loops whose inputs are known to be finite, or on a GPU where the
    /// check forces a synchronization.
    pub fn set_check_finite(&mut self, on: bool) {
        self.check_finite = on;
    }

    /// The phase x_n = exp(−α_x n dt / τ) at every sample.
    pub fn phase(&self) -> &[f64] {
        &self.host.phase
    }

    /// Basis centres c_i (phase space).
    pub fn centres(&self) -> &[f64] {
        &self.host.centres
    }

    /// Basis widths h_i (ψ_i(x) = exp(−h_i (x − c_i)²)).
    pub fn widths(&self) -> &[f64] {
        &self.host.widths
    }

    fn check(&self, p: &DmpParams) -> Result<usize> {
        let (d, k) = (self.cfg.dofs, self.cfg.basis);
        let b = p.batch();
        let expect = |what, t: &Tensor, shape: &[usize], words: String| -> Result<()> {
            if t.dims() != shape {
                return Err(DmpError::Shape {
                    what,
                    expected: words,
                    got: t.dims().to_vec(),
                });
            }
            if t.dtype() != self.dtype {
                return Err(DmpError::DType {
                    what,
                    dtype: t.dtype(),
                });
            }
            Ok(())
        };
        expect("y0", &p.y0, &[b, d], format!("(B, D) = (B, {d})"))?;
        expect("goal", &p.goal, &[b, d], format!("(B, D) = ({b}, {d})"))?;
        expect(
            "weights",
            &p.weights,
            &[b, d, k],
            format!("(B, D, K) = ({b}, {d}, {k})"),
        )?;
        if b == 0 {
            return Err(DmpError::Shape {
                what: "y0",
                expected: "a batch of at least one".into(),
                got: p.y0.dims().to_vec(),
            });
        }
        if self.check_finite {
            p.check_finite()?;
        }
        Ok(b)
    }

    /// The inputs of the linear operator, one row per (batch, DOF): `[y0, g, (g − y0)·w]`,
    /// shape (B·D, K + 2).
    fn operator_inputs(&self, p: &DmpParams, b: usize) -> Result<Tensor> {
        let (d, k) = (self.cfg.dofs, self.cfg.basis);
        let scale = (&p.goal - &p.y0)?;
        let forcing = p.weights.broadcast_mul(&scale.unsqueeze(2)?)?;
        let rows = Tensor::cat(&[p.y0.unsqueeze(2)?, p.goal.unsqueeze(2)?, forcing], 2)?;
        Ok(rows.reshape((b * d, k + 2))?)
    }

    fn apply(&self, inputs: &Tensor, op: &Tensor, op_t: &Tensor, b: usize) -> Result<Tensor> {
        let (d, t) = (self.cfg.dofs, self.cfg.steps);
        if inputs.device().is_cpu() {
            let kernel = ApplyOperator {
                op_t: op_t.clone(),
                batch: b,
                dofs: d,
            };
            return Ok(inputs.contiguous()?.apply_op1(kernel)?);
        }
        // Generic path for other devices: (B·D, K+2) @ (K+2, T) -> (B, D, T) -> (B, T, D).
        Ok(inputs
            .matmul(op)?
            .reshape((b, d, t))?
            .transpose(1, 2)?
            .contiguous()?)
    }

    /// Rolls out with the precomputed linear operator: elementwise work and one matrix
    /// multiply per output. Equal to [`Dmp::rollout_stepwise`] up to float rounding.
    /// Returns positions (B, T, D).
    pub fn rollout(&self, p: &DmpParams) -> Result<Tensor> {
        let b = self.check(p)?;
        let inputs = self.operator_inputs(p, b)?;
        self.apply(&inputs, &self.position_op, &self.position_op_t, b)
    }

    /// Like [`Dmp::rollout`], with velocities dy/dt (B, T, D) as well.
    pub fn rollout_with_velocity(&self, p: &DmpParams) -> Result<Rollout> {
        let b = self.check(p)?;
        let inputs = self.operator_inputs(p, b)?;
        Ok(Rollout {
            positions: self.apply(&inputs, &self.position_op, &self.position_op_t, b)?,
            velocities: Some(self.apply(&inputs, &self.velocity_op, &self.velocity_op_t, b)?),
        })
    }

    /// The weighted trajectory MSE of the rollout against `target` (B, T, D), fused into one
    /// differentiable op: equal (to float rounding) to
    /// `trajectory_mse(&self.rollout(p)?, target, dof_weights)`, i.e. the mean over all
    /// B·T·D elements of `w_d (y − target)²` (`dof_weights`: one weight per DOF, `None` =
    /// all ones), returned as a scalar (rank-0) tensor.
    ///
    /// Differentiable with respect to `y0`, `goal` and `weights`; `target` is a constant.
    /// On the CPU the forward pass, when any of the three needs a gradient, also computes
    /// the input gradients directly as `Aᵀ r` (A the rollout operator, r the weighted
    /// residual; see the crate docs) and the backward pass only scales them, so the
    /// trajectory never enters the autograd graph. Binaries should set `RAYON_NUM_THREADS`
    /// (see the crate docs). On other devices it falls back to the unfused
    /// [`Dmp::rollout`] + [`trajectory_mse`] (plain tensor ops, same values).
    pub fn rollout_mse(
        &self,
        p: &DmpParams,
        target: &Tensor,
        dof_weights: Option<&[f64]>,
    ) -> Result<Tensor> {
        let b = self.check(p)?;
        let (t, d, k) = (self.cfg.steps, self.cfg.dofs, self.cfg.basis);
        if target.dims() != [b, t, d] {
            return Err(DmpError::Shape {
                what: "target",
                expected: format!("(B, T, D) = ({b}, {t}, {d})"),
                got: target.dims().to_vec(),
            });
        }
        let dof_weights = crate::loss::dof_weights_or_ones(dof_weights, d)?;
        if !p.y0.device().is_cpu() {
            return trajectory_mse(&self.rollout(p)?, target, Some(&dof_weights));
        }
        let op = RolloutMse {
            op: self.position_op.clone(),
            op_t: self.position_op_t.clone(),
            target: target.detach().to_dtype(self.dtype)?.contiguous()?,
            dof_weights,
            batch: b,
            dofs: d,
            basis: k,
            needs_grad: p.y0.track_op() || p.goal.track_op() || p.weights.track_op(),
            grads: Default::default(),
        };
        Ok(p.y0
            .contiguous()?
            .apply_op3(&p.goal.contiguous()?, &p.weights.contiguous()?, op)?)
    }

    /// Runs only the two matrix products of [`Dmp::rollout_mse`] with its backward pass, for
    /// a batch of `batch`, on zero inputs: the GEMM limit of the fused op, for benchmarks
    /// (`limit_ratio` = fused forward + backward time / this time).
    ///
    /// With `whole = false` the products are called exactly as the fused op calls them (per
    /// block of the batch, same routine, shapes, layouts and threads); with `whole = true`
    /// as one call each over the whole batch, as an unblocked implementation would. CPU
    /// only.
    pub fn rollout_mse_gemms(&self, batch: usize, whole: bool) -> Result<()> {
        if batch == 0 {
            return Err(DmpError::Shape {
                what: "batch",
                expected: "a batch of at least one".into(),
                got: vec![batch],
            });
        }
        let op = (&self.position_op, &self.position_op_t);
        Ok(crate::limit::gemms(op, batch, &self.cfg, whole)?)
    }

    /// Integrates step by step (semi-implicit Euler, see the crate docs) with candle tensor
    /// ops, one step after another: the reference the operator is tested against, and the
    /// form to start from for online use. Differentiable. Returns positions and velocities.
    pub fn rollout_stepwise(&self, p: &DmpParams) -> Result<Rollout> {
        self.check(p)?;
        let c = &self.cfg;
        let kappa = c.dt / c.tau;
        let scale = (&p.goal - &p.y0)?;
        // Forcing terms for all steps at once: (B, D, K) @ (K, T) -> (B, D, T).
        let b = p.batch();
        let f_all = p
            .weights
            .reshape((b * c.dofs, c.basis))?
            .matmul(&self.forcing_basis.t()?)?
            .reshape((b, c.dofs, c.steps))?
            .broadcast_mul(&scale.unsqueeze(2)?)?;
        let mut y = p.y0.clone();
        let mut z = p.y0.zeros_like()?;
        let mut ys = Vec::with_capacity(c.steps);
        let mut vs = Vec::with_capacity(c.steps);
        for n in 0..c.steps {
            ys.push(y.clone());
            vs.push((&z / c.tau)?);
            if n + 1 == c.steps {
                break;
            }
            let f = f_all.narrow(2, n, 1)?.squeeze(2)?;
            // z ← z + κ(α_z(β_z(g − y) − z) + f);  y ← y + κ z
            let spring = ((&p.goal - &y)? * c.beta_z)?;
            let accel = (((spring - &z)? * c.alpha_z)? + f)?;
            z = (&z + (accel * kappa)?)?;
            y = (&y + (&z * kappa)?)?;
        }
        Ok(Rollout {
            positions: Tensor::stack(&ys, 1)?,
            velocities: Some(Tensor::stack(&vs, 1)?),
        })
    }

    /// Fits weights to demonstrations (B, T, D) by ridge-regularised least squares on the
    /// rollout itself: `y0` and `goal` are the demo's first and last samples and the weights
    /// minimise ‖rollout − demo‖² + λ‖(g − y0)·w‖² over the demo's T samples plus T more
    /// samples in which the rollout must hold the goal, so fit → [`Dmp::rollout`] reproduces
    /// the demo as closely as K basis functions allow and still settles at g afterwards.
    ///
    /// `ridge` is λ relative to the mean diagonal of the normal equations (1e-8 is a good
    /// default). Where `|g − y0| < 1e-9` the forcing term has no effect (it is scaled by
    /// g − y0, as in Ijspeert et al. 2013) and the weights are set to zero.
    pub fn fit(&self, demo: &Tensor, ridge: f64) -> Result<DmpParams> {
        let c = &self.cfg;
        let dims = demo.dims();
        if dims.len() != 3 || dims[1] != c.steps || dims[2] != c.dofs || dims[0] == 0 {
            return Err(DmpError::Shape {
                what: "demo",
                expected: format!("(B, T, D) = (B ≥ 1, {}, {})", c.steps, c.dofs),
                got: dims.to_vec(),
            });
        }
        if demo.dtype() != self.dtype {
            return Err(DmpError::DType {
                what: "demo",
                dtype: demo.dtype(),
            });
        }
        if !(ridge.is_finite() && ridge >= 0.0) {
            return Err(DmpError::InvalidConfig {
                field: "ridge",
                value: ridge.to_string(),
                reason: "must be finite and >= 0",
            });
        }
        let b = dims[0];
        let y0 = demo.narrow(1, 0, 1)?.squeeze(1)?;
        let goal = demo.narrow(1, c.steps - 1, 1)?.squeeze(1)?;
        ensure_finite(demo, "demo")?;
        let dev = demo.device();
        let t = c.steps;
        let a = self.position_op.narrow(0, 0, 1)?; // (1, T)
        let bg = self.position_op.narrow(0, 1, 1)?;
        // Residual the forcing term must explain, per (batch, DOF): (B·D, T).
        let demo_rows = demo
            .transpose(1, 2)?
            .contiguous()?
            .reshape((b * c.dofs, t))?;
        let y0r = y0.reshape((b * c.dofs, 1))?;
        let gr = goal.reshape((b * c.dofs, 1))?;
        let resid = ((demo_rows - y0r.broadcast_mul(&a)?)? - gr.broadcast_mul(&bg)?)?;
        let (proj, hold) = self.fit_host.fit_projection(t, ridge);
        let proj = Tensor::from_slice(&proj, (t, c.basis), dev)?.to_dtype(self.dtype)?;
        let hold = Tensor::from_slice(&hold, (1, c.basis), dev)?.to_dtype(self.dtype)?;
        let scale = (&gr - &y0r)?;
        let usable = scale.abs()?.ge(1e-9)?;
        let safe = usable.where_cond(&scale, &scale.ones_like()?)?;
        // w = r P / (g − y0) + q, zero where g = y0.
        let w = resid
            .matmul(&proj)?
            .broadcast_div(&safe)?
            .broadcast_add(&hold)?
            .broadcast_mul(&usable.to_dtype(self.dtype)?)?;
        Ok(DmpParams::new(y0, goal, w.reshape((b, c.dofs, c.basis))?))
    }
}
