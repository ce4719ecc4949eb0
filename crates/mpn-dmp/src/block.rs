//! One block of batch elements of the fused rollout + MSE: forward product, residual and
//! its reduction, backward product and chain rule, back to back.
//!
//! A block is sized so that its trajectory (T × nb·D) stays in the core's cache between the
//! two products: the residual pass then reads the forward product where the GEMM left it and
//! writes the residual where the second GEMM reads it, instead of streaming a (T, B·D)
//! buffer through memory three times. Blocks are independent, so any thread may run any
//! block and the result does not depend on which one did: for a given block size, results
//! are the same to the bit on every run.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, Layout, Result, WithDType};

use crate::residual::Residual;

/// Trajectory elements (T · nb · D) a block may hold: enough that the two products per block
/// amortize their call overhead, few enough that a block's forward product and its target
/// stay in a per-core cache.
const BLOCK_ELEMS: usize = 64 * 1024;

/// Batch elements per block for T steps and D DOFs: the largest power of two within
/// [`BLOCK_ELEMS`] (at least one, at most the batch). Powers of two, rather than the largest
/// count that fits, because a sweep over block sizes found the products faster on such
/// column counts.
pub(crate) fn block_batches(steps: usize, dofs: usize, batch: usize) -> usize {
    let most = (BLOCK_ELEMS / (steps * dofs).max(1)).max(1);
    (1 << most.ilog2()).min(batch.max(1))
}

/// Everything a block reads: the whole call's inputs (blocks slice their own rows).
pub(crate) struct Inputs<'a, T> {
    /// Start positions (B·D).
    pub y0: &'a [T],
    /// Goals (B·D).
    pub goal: &'a [T],
    /// Weights (B·D·K).
    pub weights: &'a [T],
    /// Target (B, T, D), contiguous.
    pub target: &'a [T],
    /// The position operator (K + 2, T), contiguous.
    pub op: &'a CpuStorage,
    /// Its transpose (T, K + 2), contiguous.
    pub op_t: &'a CpuStorage,
    /// `2 w_d / N` per DOF.
    pub scale: &'a [T],
    /// Time steps T.
    pub steps: usize,
    /// DOFs D.
    pub dofs: usize,
    /// Basis functions K.
    pub basis: usize,
}

/// What a block writes: its rows' slices of the call's outputs.
pub(crate) struct Outputs<'a, T> {
    /// Σ_t (y − y*)² per row (nb·D), in f64.
    pub sums: &'a mut [f64],
    /// Unscaled gradients (upstream gradient 1) of y0, g (nb·D each) and w (nb·D·K); `None`
    /// when no input needs a gradient.
    pub grads: Option<(&'a mut [T], &'a mut [T], &'a mut [T])>,
}

/// Runs block `[b0, b0 + nb)` of the batch.
pub(crate) fn run<T: Residual>(
    x: &Inputs<'_, T>,
    b0: usize,
    nb: usize,
    out: &mut Outputs<'_, T>,
) -> Result<()> {
    let (t, d, k) = (x.steps, x.dofs, x.basis);
    let (n, kp) = (nb * d, k + 2);
    let rows = b0 * d..(b0 + nb) * d;
    let (y0, goal) = (&x.y0[rows.clone()], &x.goal[rows.clone()]);
    let weights = &x.weights[rows.start * k..rows.end * k];
    let inputs = T::to_cpu_storage_owned(operator_rows(y0, goal, weights, k));
    let pred = forward_product(x.op_t, &inputs, 0, t, n, kp)?;
    let mut pred = T::cpu_storage_data(pred)?;
    let target = &x.target[b0 * t * d..(b0 + nb) * t * d];
    T::residual_pass(&mut pred, target, x.scale, t, out.sums);
    let Some((dy0, dg, dw)) = out.grads.as_mut() else {
        return Ok(());
    };
    let g_t = backward_product(x.op, &T::to_cpu_storage_owned(pred), t, n, kp)?;
    chain_rule(
        T::cpu_storage_as_slice(&g_t)?,
        y0,
        goal,
        weights,
        k,
        dy0,
        dg,
        dw,
    );
    Ok(())
}

/// The forward product `y = A x` of `n` operator-input rows: `op_t` (T, K') times the rows
/// (n, K') at element `offset` of `inputs`, transposed as a view, so the product is (T, n)
/// = (T, nb, D), the layout in which every (step, batch element) of the target is D
/// contiguous values.
pub(crate) fn forward_product(
    op_t: &CpuStorage,
    inputs: &CpuStorage,
    offset: usize,
    t: usize,
    n: usize,
    kp: usize,
) -> Result<CpuStorage> {
    let inputs_t = Layout::contiguous_with_offset((n, kp), offset).transpose(0, 1)?;
    op_t.matmul(
        inputs,
        (1, t, n, kp),
        &Layout::contiguous((t, kp)),
        &inputs_t,
    )
}

/// The backward product `Gᵀ = A r`: `op` (K', T) times the residual (T, n), both
/// contiguous; (K', n).
pub(crate) fn backward_product(
    op: &CpuStorage,
    resid: &CpuStorage,
    t: usize,
    n: usize,
    kp: usize,
) -> Result<CpuStorage> {
    op.matmul(
        resid,
        (1, kp, n, t),
        &Layout::contiguous((kp, t)),
        &Layout::contiguous((t, n)),
    )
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

/// The input gradients from `Gᵀ = A r` (K + 2, n) for an upstream gradient of 1, per row
/// with `s = g − y0`: `∂y0 = G₀ − Σ_k G_{2+k} w_k`, `∂g = G₁ + Σ_k G_{2+k} w_k`,
/// `∂w_k = s · G_{2+k}`.
#[allow(clippy::too_many_arguments)]
fn chain_rule<T: WithDType>(
    g_t: &[T],
    y0: &[T],
    goal: &[T],
    w: &[T],
    k: usize,
    dy0: &mut [T],
    dg: &mut [T],
    dw: &mut [T],
) {
    let n = y0.len();
    for (j, (((wr, dwr), (&a, &b)), (oy, og))) in w
        .chunks_exact(k)
        .zip(dw.chunks_exact_mut(k))
        .zip(y0.iter().zip(goal))
        .zip(dy0.iter_mut().zip(dg.iter_mut()))
        .enumerate()
    {
        let s = b - a;
        let mut forcing = T::zero();
        for (i, (&wk, o)) in wr.iter().zip(dwr.iter_mut()).enumerate() {
            let gk = g_t[(2 + i) * n + j];
            forcing += gk * wk;
            *o = gk * s;
        }
        *oy = g_t[j] - forcing;
        *og = g_t[n + j] + forcing;
    }
}

/// Deterministic values in [-1, 1) times `scale`, for the unit tests of the fused op.
#[cfg(test)]
pub(crate) fn test_values<T: WithDType>(seed: u32, n: usize, scale: f64) -> Vec<T> {
    let mut s = seed.wrapping_mul(2_654_435_761) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            T::from_f64((s as f64 / u32::MAX as f64 * 2.0 - 1.0) * scale)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_are_powers_of_two_within_the_budget() {
        assert_eq!(block_batches(400, 7, 256), 16);
        assert_eq!(block_batches(400, 7, 10), 10);
        assert_eq!(block_batches(100_000, 7, 256), 1);
        assert_eq!(block_batches(1, 1, 1 << 20), 1 << 16);
    }
}
