//! Rollout and weighted trajectory MSE fused into one differentiable CPU op.
//!
//! The rollout is linear in the operator inputs `x = [y0, g, (g − y0)·w]` (one row of
//! K + 2 per batch and DOF): `y = A x` with the fixed (T, K + 2) operator A. For the loss
//! `L = Σ w_d (y − y*)² / N` the gradient of the inputs is therefore `Aᵀ r` with the
//! weighted residual `r = 2 w_d (y − y*) / N`, and the chain rule through the bilinear
//! forcing input gives, per (batch, DOF) row with `G = Aᵀ r` and `s = g − y0`:
//!
//! ```text
//! ∂L/∂y0 = G₀ − Σ_k G_{2+k} w_k,   ∂L/∂g = G₁ + Σ_k G_{2+k} w_k,   ∂L/∂w_k = s · G_{2+k}.
//! ```
//!
//! The forward pass builds `x` in one host loop, multiplies once (candle's CPU matmul, into
//! the (T, B·D) layout, so no permute of the trajectory is needed) and reduces the residual
//! in the same pass that stores `r` for the backward pass. The backward pass is one more
//! matmul (`rᵀ A`) and one loop over the B·D rows. No (B, T, D) tensor ever enters
//! candle's autograd graph: the graph holds this one node.

use std::sync::Mutex;

use candle_core::backend::BackendStorage;
use candle_core::{
    bail, CpuStorage, CustomOp3, DType, Device, Layout, Result, Shape, Storage, Tensor, WithDType,
};

/// `(y0 (B, D), g (B, D), w (B, D, K))` ↦ the scalar `Σ w_d (A x − target)² / N`.
pub(crate) struct RolloutMse {
    /// The transposed position operator (T, K + 2), contiguous, on the CPU.
    pub op_t: Tensor,
    /// The target (B, T, D), contiguous, detached, in the DMP's dtype.
    pub target: Tensor,
    /// Per-DOF weights w_d (length D).
    pub dof_weights: Vec<f64>,
    /// Batch size B.
    pub batch: usize,
    /// DOFs D.
    pub dofs: usize,
    /// Basis functions K.
    pub basis: usize,
    /// `2 w_d (y − target) / N`, laid out (T, B·D): written by the forward pass, read by
    /// the backward pass.
    pub residual: Mutex<Option<CpuStorage>>,
}

/// The contiguous host slice of a storage, or an error naming the argument.
fn host<'a, T: WithDType>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [T]> {
    let Some((a, b)) = l.contiguous_offsets() else {
        bail!("dmp-rollout-mse: `{what}` must be contiguous")
    };
    Ok(&s.as_slice::<T>()?[a..b])
}

/// The operator inputs `[y0, g, (g − y0)·w]`, one row of K + 2 per (batch, DOF), computed
/// with exactly the arithmetic of the unfused path (`s = g − y0`, then `w · s`).
fn operator_rows<T: WithDType>(y0: &[T], g: &[T], w: &[T], k: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(y0.len() * (k + 2));
    for ((&a, &b), wr) in y0.iter().zip(g).zip(w.chunks_exact(k)) {
        out.push(a);
        out.push(b);
        let s = b - a;
        out.extend(wr.iter().map(|&x| x * s));
    }
    out
}

/// Appends `scale_d · (pred − target)` in the (T, B·D) layout of `pred` to `resid` and
/// returns Σ (pred − target)² per DOF. `pred` is (T, B, D), `target` (B, T, D). Squares are
/// summed in T over one time step (B terms per DOF), then in f64.
fn residual_rows<T: WithDType, const D: usize>(
    pred: &[T],
    target: &[T],
    scale: &[T],
    t: usize,
    resid: &mut Vec<T>,
) -> Vec<f64> {
    let bd = pred.len() / t.max(1);
    let scale: [T; D] = std::array::from_fn(|j| scale[j]);
    let mut acc = [0.0f64; D];
    for (ti, p_t) in pred.chunks_exact(bd).enumerate() {
        let mut part = [T::zero(); D];
        for (bi, p_row) in p_t.chunks_exact(D).enumerate() {
            let at = (bi * t + ti) * D;
            let y_row = &target[at..at + D];
            let mut out = [T::zero(); D];
            for j in 0..D {
                let e = p_row[j] - y_row[j];
                part[j] += e * e;
                out[j] = scale[j] * e;
            }
            resid.extend_from_slice(&out);
        }
        for (a, q) in acc.iter_mut().zip(part) {
            *a += q.to_f64();
        }
    }
    acc.to_vec()
}

/// [`residual_rows`] for any number of DOFs.
fn residual_rows_dyn<T: WithDType>(
    pred: &[T],
    target: &[T],
    scale: &[T],
    t: usize,
    d: usize,
    resid: &mut Vec<T>,
) -> Vec<f64> {
    let bd = pred.len() / t.max(1);
    let mut acc = vec![0.0f64; d];
    let mut part = vec![T::zero(); d];
    for (ti, p_t) in pred.chunks_exact(bd).enumerate() {
        for (bi, p_row) in p_t.chunks_exact(d).enumerate() {
            let at = (bi * t + ti) * d;
            resid.extend(
                p_row
                    .iter()
                    .zip(&target[at..at + d])
                    .zip(part.iter_mut())
                    .zip(scale)
                    .map(|(((&p, &y), a), &c)| {
                        let e = p - y;
                        *a += e * e;
                        c * e
                    }),
            );
        }
        for (a, q) in acc.iter_mut().zip(part.iter_mut()) {
            *a += q.to_f64();
            *q = T::zero();
        }
    }
    acc
}

impl RolloutMse {
    fn steps(&self) -> usize {
        self.op_t.dims()[0]
    }

    /// Forward pass in dtype `T`: returns the loss and stores the scaled residual.
    fn forward<T: WithDType>(
        &self,
        y0: (&CpuStorage, &Layout),
        g: (&CpuStorage, &Layout),
        w: (&CpuStorage, &Layout),
    ) -> Result<f64> {
        let (b, d, k, t) = (self.batch, self.dofs, self.basis, self.steps());
        let (bd, kp) = (b * d, k + 2);
        let rows = operator_rows(
            host::<T>(y0.0, y0.1, "y0")?,
            host::<T>(g.0, g.1, "goal")?,
            host::<T>(w.0, w.1, "weights")?,
            k,
        );
        if rows.len() != bd * kp {
            bail!("dmp-rollout-mse: inputs do not match ({b}, {d}, {k})")
        }
        let rows = T::to_cpu_storage_owned(rows);
        let (op_storage, op_layout) = self.op_t.storage_and_layout();
        let Storage::Cpu(op) = &*op_storage else {
            bail!("dmp-rollout-mse: operator is not on the CPU")
        };
        // (T, K') @ (K', B·D): the rows, transposed as a view. The result's layout is
        // (T, B, D).
        let rows_t = Layout::contiguous((bd, kp)).transpose(0, 1)?;
        let pred = op.matmul(&rows, (1, t, bd, kp), op_layout, &rows_t)?;
        let pred = pred.as_slice::<T>()?;
        let (tgt_storage, tgt_layout) = self.target.storage_and_layout();
        let Storage::Cpu(tgt) = &*tgt_storage else {
            bail!("dmp-rollout-mse: target is not on the CPU")
        };
        let target = host::<T>(tgt, tgt_layout, "target")?;
        let n = (b * t * d) as f64;
        let scale: Vec<T> = self
            .dof_weights
            .iter()
            .map(|w| T::from_f64(2.0 * w / n))
            .collect();
        let mut resid = Vec::with_capacity(t * bd);
        let acc = match d {
            // The robot's 7 DOFs: rows as fixed-size arrays, so the per-DOF sums stay in
            // registers (≈ 2× faster than the general loop).
            7 => residual_rows::<T, 7>(pred, target, &scale, t, &mut resid),
            _ => residual_rows_dyn(pred, target, &scale, t, d, &mut resid),
        };
        *self
            .residual
            .lock()
            .map_err(|_| candle_core::Error::Msg("dmp-rollout-mse: poisoned cache".into()))? =
            Some(T::to_cpu_storage_owned(resid));
        Ok(acc
            .iter()
            .zip(&self.dof_weights)
            .map(|(a, w)| a * w)
            .sum::<f64>()
            / n)
    }

    /// Backward pass in dtype `T`: gradients of y0, g and w for an upstream gradient `up`.
    fn backward<T: WithDType>(
        &self,
        y0: &Tensor,
        g: &Tensor,
        w: &Tensor,
        up: f64,
    ) -> Result<(Vec<T>, Vec<T>, Vec<T>)> {
        let (b, d, k, t) = (self.batch, self.dofs, self.basis, self.steps());
        let (bd, kp) = (b * d, k + 2);
        let cache = self
            .residual
            .lock()
            .map_err(|_| candle_core::Error::Msg("dmp-rollout-mse: poisoned cache".into()))?;
        let Some(resid) = cache.as_ref() else {
            bail!("dmp-rollout-mse: backward before forward")
        };
        let (op_storage, op_layout) = self.op_t.storage_and_layout();
        let Storage::Cpu(op) = &*op_storage else {
            bail!("dmp-rollout-mse: operator is not on the CPU")
        };
        // (B·D, T) @ (T, K'): the residual (T, B·D) transposed as a view.
        let r_t = Layout::contiguous((t, bd)).transpose(0, 1)?;
        let grad_rows = resid.matmul(op, (1, bd, kp, t), &r_t, op_layout)?;
        let grad_rows = grad_rows.as_slice::<T>()?;
        let read = |x: &Tensor, what: &str| -> Result<Vec<T>> {
            let (s, l) = x.storage_and_layout();
            let Storage::Cpu(c) = &*s else {
                bail!("dmp-rollout-mse: `{what}` is not on the CPU")
            };
            Ok(host::<T>(c, l, what)?.to_vec())
        };
        let (y0, g, w) = (read(y0, "y0")?, read(g, "goal")?, read(w, "weights")?);
        let up = T::from_f64(up);
        let (mut dy0, mut dg, mut dw) = (
            Vec::with_capacity(bd),
            Vec::with_capacity(bd),
            Vec::with_capacity(bd * k),
        );
        for (((gr, wr), &a), &bb) in grad_rows
            .chunks_exact(kp)
            .zip(w.chunks_exact(k))
            .zip(&y0)
            .zip(&g)
        {
            let s = (bb - a) * up;
            let mut forcing = T::zero();
            for (&gk, &wk) in gr[2..].iter().zip(wr) {
                forcing += gk * wk;
                dw.push(gk * s);
            }
            dy0.push((gr[0] - forcing) * up);
            dg.push((gr[1] + forcing) * up);
        }
        Ok((dy0, dg, dw))
    }
}

impl CustomOp3 for RolloutMse {
    fn name(&self) -> &'static str {
        "dmp-rollout-mse"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let out = match s1.dtype() {
            DType::F32 => CpuStorage::F32(vec![
                self.forward::<f32>((s1, l1), (s2, l2), (s3, l3))? as f32
            ]),
            DType::F64 => {
                CpuStorage::F64(vec![self.forward::<f64>((s1, l1), (s2, l2), (s3, l3))?])
            }
            dt => bail!("dmp-rollout-mse: unsupported dtype {dt:?}"),
        };
        Ok((out, Shape::from(())))
    }

    fn bwd(
        &self,
        y0: &Tensor,
        g: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let up = grad.to_dtype(DType::F64)?.to_scalar::<f64>()?;
        let (b, d, k) = (self.batch, self.dofs, self.basis);
        let dev = Device::Cpu;
        let (dy0, dg, dw) = match y0.dtype() {
            DType::F32 => {
                let (a, bb, c) = self.backward::<f32>(y0, g, w, up)?;
                (
                    Tensor::from_vec(a, (b, d), &dev)?,
                    Tensor::from_vec(bb, (b, d), &dev)?,
                    Tensor::from_vec(c, (b, d, k), &dev)?,
                )
            }
            DType::F64 => {
                let (a, bb, c) = self.backward::<f64>(y0, g, w, up)?;
                (
                    Tensor::from_vec(a, (b, d), &dev)?,
                    Tensor::from_vec(bb, (b, d), &dev)?,
                    Tensor::from_vec(c, (b, d, k), &dev)?,
                )
            }
            dt => bail!("dmp-rollout-mse: unsupported dtype {dt:?}"),
        };
        // Constant inputs (e.g. the start state taken from data) get no gradient buffer.
        let keep = |x: &Tensor, gx: Tensor| x.track_op().then_some(gx);
        Ok((keep(y0, dy0), keep(g, dg), keep(w, dw)))
    }
}
