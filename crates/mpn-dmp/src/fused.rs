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
//! These gradients are linear in the upstream gradient, so the forward pass computes them
//! for an upstream gradient of 1 (when any input needs one) and the backward pass only
//! scales them: nothing is recomputed and the residual never outlives the forward pass. The
//! forward pass splits the batch into cache-sized blocks ([`crate::block`]) run in parallel
//! on candle's thread pool, each doing both of its products and everything in between while
//! its trajectory is in cache. No (B, T, D) tensor ever enters candle's autograd graph: the
//! graph holds this one node.

use std::sync::Mutex;

use candle_core::backend::BackendStorage;
use candle_core::{
    bail, CpuStorage, CustomOp3, DType, Device, Layout, Result, Shape, Storage, Tensor, WithDType,
};

use crate::block::{self, Inputs, Outputs};
use crate::residual::Residual;
use crate::schedule;

/// `(y0 (B, D), g (B, D), w (B, D, K))` ↦ the scalar `Σ w_d (A x − target)² / N`.
pub(crate) struct RolloutMse {
    /// The position operator (K + 2, T), contiguous, on the CPU.
    pub op: Tensor,
    /// Its transpose (T, K + 2), contiguous, on the CPU.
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
    /// Whether any input needs a gradient: only then does the forward pass compute them.
    pub needs_grad: bool,
    /// The gradients of y0, g and w for an upstream gradient of 1: written by the forward
    /// pass, scaled by the backward pass.
    pub grads: Mutex<Option<[Tensor; 3]>>,
}

/// The contiguous host slice of a storage, or an error naming the argument.
fn host<'a, T: WithDType>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [T]> {
    let Some((a, b)) = l.contiguous_offsets() else {
        bail!("dmp-rollout-mse: `{what}` must be contiguous")
    };
    Ok(&s.as_slice::<T>()?[a..b])
}

/// Runs `f` on the CPU storage of `t` (a contiguous host tensor).
fn with_cpu<R>(t: &Tensor, what: &str, f: impl FnOnce(&CpuStorage) -> Result<R>) -> Result<R> {
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(s) = &*storage else {
        bail!("dmp-rollout-mse: {what} is not on the CPU")
    };
    if !layout.is_contiguous() || layout.start_offset() != 0 {
        bail!("dmp-rollout-mse: {what} must be contiguous")
    }
    f(s)
}

impl RolloutMse {
    fn steps(&self) -> usize {
        self.op_t.dims()[0]
    }

    /// Forward pass in dtype `T`: returns the loss and, if needed, stores the gradients.
    fn forward<T: Residual>(
        &self,
        y0: (&CpuStorage, &Layout),
        g: (&CpuStorage, &Layout),
        w: (&CpuStorage, &Layout),
    ) -> Result<f64> {
        let (b, d, k, t) = (self.batch, self.dofs, self.basis, self.steps());
        let bd = b * d;
        let (y0, g, w) = (
            host::<T>(y0.0, y0.1, "y0")?,
            host::<T>(g.0, g.1, "goal")?,
            host::<T>(w.0, w.1, "weights")?,
        );
        if y0.len() != bd || g.len() != bd || w.len() != bd * k {
            bail!("dmp-rollout-mse: inputs do not match ({b}, {d}, {k})")
        }
        let n = (b * t * d) as f64;
        let scale: Vec<T> = self
            .dof_weights
            .iter()
            .map(|w| T::from_f64(2.0 * w / n))
            .collect();
        let mut sums = vec![0.0f64; bd];
        let mut grads = if self.needs_grad {
            vec![
                vec![T::zero(); bd],
                vec![T::zero(); bd],
                vec![T::zero(); bd * k],
            ]
        } else {
            Vec::new()
        };
        with_cpu(&self.op, "operator", |op| {
            with_cpu(&self.op_t, "operator", |op_t| {
                with_cpu(&self.target, "target", |target| {
                    let target = T::cpu_storage_as_slice(target)?;
                    if target.len() != b * t * d {
                        bail!("dmp-rollout-mse: target does not match ({b}, {t}, {d})")
                    }
                    let inputs = Inputs {
                        y0,
                        goal: g,
                        weights: w,
                        target,
                        op,
                        op_t,
                        scale: &scale,
                        steps: t,
                        dofs: d,
                        basis: k,
                    };
                    let nb = schedule::block_batches(t, d, b);
                    run_blocks(&inputs, b, nb, &mut sums, &mut grads)
                })
            })
        })?;
        if self.needs_grad {
            let Ok([dy0, dg, dw]) = <[Vec<T>; 3]>::try_from(grads) else {
                bail!("dmp-rollout-mse: lost a gradient buffer")
            };
            let dev = Device::Cpu;
            *self.lock()? = Some([
                Tensor::from_vec(dy0, (b, d), &dev)?,
                Tensor::from_vec(dg, (b, d), &dev)?,
                Tensor::from_vec(dw, (b, d, k), &dev)?,
            ]);
        }
        // Rows in order, so the sum does not depend on how the blocks were scheduled.
        Ok(sums
            .chunks_exact(d)
            .flat_map(|row| row.iter().zip(&self.dof_weights).map(|(s, w)| s * w))
            .sum::<f64>()
            / n)
    }

    fn lock(&self) -> Result<std::sync::MutexGuard<'_, Option<[Tensor; 3]>>> {
        self.grads
            .lock()
            .map_err(|_| candle_core::Error::Msg("dmp-rollout-mse: poisoned cache".into()))
    }
}

/// Runs every block of `nb` batch elements, each writing its own rows of `sums` and (when
/// not empty) of the three gradient buffers `grads`.
fn run_blocks<T: Residual>(
    x: &Inputs<'_, T>,
    batch: usize,
    nb: usize,
    sums: &mut [f64],
    grads: &mut [Vec<T>],
) -> Result<()> {
    let (d, k) = (x.dofs, x.basis);
    let blocks = batch.div_ceil(nb);
    let mut sums_it = sums.chunks_mut(nb * d);
    let mut grads_it = match grads {
        [dy0, dg, dw] => Some((
            dy0.chunks_mut(nb * d),
            dg.chunks_mut(nb * d),
            dw.chunks_mut(nb * d * k),
        )),
        _ => None,
    };
    let mut slots = Vec::with_capacity(blocks);
    for _ in 0..blocks {
        let grads = match grads_it.as_mut() {
            Some((a, b, c)) => match (a.next(), b.next(), c.next()) {
                (Some(a), Some(b), Some(c)) => Some((a, b, c)),
                _ => bail!("dmp-rollout-mse: gradient buffers do not match the batch"),
            },
            None => None,
        };
        let Some(sums) = sums_it.next() else {
            bail!("dmp-rollout-mse: loss buffer does not match the batch")
        };
        slots.push(Mutex::new(Outputs { sums, grads }));
    }
    schedule::for_each_block(blocks, |i| {
        let b0 = i * nb;
        let mut out = slots[i]
            .lock()
            .map_err(|_| candle_core::Error::Msg("dmp-rollout-mse: poisoned block".into()))?;
        block::run(x, b0, nb.min(batch - b0), &mut out)
    })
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
        let cache = self.lock()?;
        let Some(unit) = cache.as_ref() else {
            bail!("dmp-rollout-mse: backward without a forward pass that kept gradients")
        };
        // Candle's backprop never writes into a gradient, so the cached tensors can be
        // handed out as they are when there is nothing to scale.
        let scaled = |t: &Tensor| -> Result<Tensor> {
            if up == 1.0 {
                Ok(t.clone())
            } else {
                t.affine(up, 0.0)
            }
        };
        // Constant inputs (e.g. the start state taken from data) get no gradient buffer.
        let keep = |x: &Tensor, gx: &Tensor| -> Result<Option<Tensor>> {
            x.track_op().then(|| scaled(gx)).transpose()
        };
        Ok((keep(y0, &unit[0])?, keep(g, &unit[1])?, keep(w, &unit[2])?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Loss sums and gradients of one call with blocks of `nb` batch elements.
    fn outputs<T: Residual>(b: usize, d: usize, k: usize, t: usize, nb: usize) -> Vec<Vec<f64>> {
        let v = block::test_values::<T>;
        let (op, op_t) = (v(1, (k + 2) * t, 1.0), v(2, (k + 2) * t, 1.0));
        let (op, op_t) = (T::to_cpu_storage_owned(op), T::to_cpu_storage_owned(op_t));
        let (y0, goal, w, target) = (
            v(3, b * d, 1.0),
            v(4, b * d, 1.0),
            v(5, b * d * k, 30.0),
            v(6, b * t * d, 1.0),
        );
        let scale = v(7, d, 0.01);
        let x = Inputs {
            y0: &y0,
            goal: &goal,
            weights: &w,
            target: &target,
            op: &op,
            op_t: &op_t,
            scale: &scale,
            steps: t,
            dofs: d,
            basis: k,
        };
        let mut sums = vec![0.0; b * d];
        let mut grads = vec![
            vec![T::zero(); b * d],
            vec![T::zero(); b * d],
            vec![T::zero(); b * d * k],
        ];
        run_blocks(&x, b, nb, &mut sums, &mut grads).unwrap();
        let mut out = vec![sums];
        out.extend(
            grads
                .into_iter()
                .map(|g| g.into_iter().map(|x| x.to_f64()).collect()),
        );
        out
    }

    /// Max |a − b| / max(1, max |b|) over all outputs.
    fn rel_diff(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(a, b)| {
                let scale = b.iter().fold(1.0f64, |m, x| m.max(x.abs()));
                a.iter()
                    .zip(b)
                    .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
                    / scale
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn blocks_are_reproducible_and_agree_across_sizes() {
        // D = 7 and 5 take the fixed-size kernels, 3 the general one; T = 37 has a partial
        // chunk of steps.
        for (b, d, k, t) in [(13, 7, 6, 37), (9, 5, 4, 40), (11, 3, 5, 33)] {
            let whole = outputs::<f32>(b, d, k, t, b);
            let whole64 = outputs::<f64>(b, d, k, t, b);
            for nb in [1, 2, 4, 5] {
                let once = outputs::<f32>(b, d, k, t, nb);
                // Same block size: the same bits, however the blocks were scheduled.
                assert_eq!(
                    outputs::<f32>(b, d, k, t, nb),
                    once,
                    "f32 {b}x{d}x{k}x{t}/{nb}"
                );
                // Other block sizes: gemm may pick other kernels for narrow products, so
                // only the last bits may differ.
                let e = rel_diff(&once, &whole);
                assert!(e < 1e-5, "f32 {b}x{d}x{k}x{t}, nb = {nb}: {e:e}");
                let e = rel_diff(&outputs::<f64>(b, d, k, t, nb), &whole64);
                assert!(e < 1e-12, "f64 {b}x{d}x{k}x{t}, nb = {nb}: {e:e}");
            }
        }
    }
}
