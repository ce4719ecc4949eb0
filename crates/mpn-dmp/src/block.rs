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

/// Time steps per chunk of the residual pass (see [`residual_runs`]).
const STEPS: usize = 8;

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
pub(crate) fn run<T: WithDType>(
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
    // The robot's 7 DOFs (and its neighbours) get a kernel with D known at compile time.
    match d {
        5 => residual_runs::<T, 5>(&mut pred, target, x.scale, t, out.sums),
        6 => residual_runs::<T, 6>(&mut pred, target, x.scale, t, out.sums),
        7 => residual_runs::<T, 7>(&mut pred, target, x.scale, t, out.sums),
        8 => residual_runs::<T, 8>(&mut pred, target, x.scale, t, out.sums),
        _ => residual(&mut pred, target, x.scale, t, d, out.sums),
    }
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

/// Overwrites `pred` (T, nb·D) with `scale_d · (pred − target)` and stores Σ_t (pred −
/// target)² per row in `sums` (nb·D). `target` is (nb, T, D).
///
/// Squares are summed per row in `T` in two accumulators, one for even and one for odd
/// steps, each in step order, then the two in f64: a fixed order that no block size or
/// thread count changes.
fn residual<T: WithDType>(
    pred: &mut [T],
    target: &[T],
    scale: &[T],
    t: usize,
    d: usize,
    sums: &mut [f64],
) {
    let n = sums.len();
    // [even steps | odd steps], one accumulator per row each.
    let mut acc = vec![T::zero(); 2 * n];
    for (ti, row) in pred.chunks_exact_mut(n).enumerate() {
        let parity = (ti % 2) * n;
        for (bi, p) in row.chunks_exact_mut(d).enumerate() {
            let y = &target[(bi * t + ti) * d..(bi * t + ti + 1) * d];
            let a = &mut acc[parity + bi * d..parity + (bi + 1) * d];
            for (((p, &y), a), &c) in p.iter_mut().zip(y).zip(a).zip(scale) {
                let e = *p - y;
                *a += e * e;
                *p = c * e;
            }
        }
    }
    for (j, s) in sums.iter_mut().enumerate() {
        *s = acc[j].to_f64() + acc[n + j].to_f64();
    }
}

/// [`residual`] for 5 ≤ D ≤ 8 DOFs known at compile time, with the same arithmetic and
/// summation order (so the same bits): each (step, batch element) run of D values is two
/// 4-lane vectors at offsets 0 and D − 4, which overlap for D < 8 (the overlapping lanes of
/// the second are left out of the sums and store the same value twice).
///
/// The loop takes [`STEPS`] steps of every batch element in turn, so those rows of `pred`
/// stay in the L1 cache while each batch element's target is read as its own stream, and
/// the even/odd accumulators of a batch element stay in registers for those steps.
fn residual_runs<T: WithDType, const D: usize>(
    pred: &mut [T],
    target: &[T],
    scale: &[T],
    t: usize,
    sums: &mut [f64],
) {
    let n = sums.len();
    let nb = n / D;
    let hi = D - 4;
    let c = [lanes4(scale, 0), lanes4(scale, hi)];
    // Per batch element: [even steps, odd steps] × [low, high vector].
    let mut acc = vec![[[T::zero(); 4]; 4]; nb];
    for (t0, rows) in (0..t).step_by(STEPS).zip(pred.chunks_mut(STEPS * n)) {
        let steps = STEPS.min(t - t0);
        for (bi, a) in acc.iter_mut().enumerate() {
            let y = &target[(bi * t + t0) * D..(bi * t + t0 + steps) * D];
            let (mut even, mut odd) = ([a[0], a[1]], [a[2], a[3]]);
            let pairs = y.chunks_exact(2 * D);
            let tail = pairs.remainder();
            let mut at = bi * D;
            for y in pairs {
                residual_run::<T, D>(&mut rows[at..at + D], &y[..D], &c, &mut even);
                at += n;
                residual_run::<T, D>(&mut rows[at..at + D], &y[D..], &c, &mut odd);
                at += n;
            }
            if !tail.is_empty() {
                residual_run::<T, D>(&mut rows[at..at + D], tail, &c, &mut even);
            }
            *a = [even[0], even[1], odd[0], odd[1]];
        }
    }
    for (a, row_sums) in acc.iter().zip(sums.chunks_exact_mut(D)) {
        for (j, s) in row_sums.iter_mut().enumerate() {
            let (v, lane) = if j < 4 { (0, j) } else { (1, j - hi) };
            *s = a[v][lane].to_f64() + a[2 + v][lane].to_f64();
        }
    }
}

/// Four values of `x` from `at`.
#[inline(always)]
fn lanes4<T: WithDType>(x: &[T], at: usize) -> [T; 4] {
    std::array::from_fn(|j| x[at + j])
}

/// One run of [`residual_runs`]: `p` (D values) becomes `c ⊙ (p − y)`, and `(p − y)²` is
/// added to `acc`, lane by lane, without the second vector's lanes that repeat the first's.
#[inline(always)]
fn residual_run<T: WithDType, const D: usize>(
    p: &mut [T],
    y: &[T],
    c: &[[T; 4]; 2],
    acc: &mut [[T; 4]; 2],
) {
    let hi = D - 4;
    let (p0, p1) = (lanes4(p, 0), lanes4(p, hi));
    let (y0, y1) = (lanes4(y, 0), lanes4(y, hi));
    let e0: [T; 4] = std::array::from_fn(|j| p0[j] - y0[j]);
    let e1: [T; 4] = std::array::from_fn(|j| {
        if j + hi >= 4 {
            p1[j] - y1[j]
        } else {
            T::zero()
        }
    });
    for j in 0..4 {
        acc[0][j] += e0[j] * e0[j];
        acc[1][j] += e1[j] * e1[j];
    }
    for j in 0..4 {
        p[hi + j] = c[1][j] * (p1[j] - y1[j]);
    }
    for j in 0..4 {
        p[j] = c[0][j] * e0[j];
    }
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

    /// The fixed-D kernel against the general one on the same data: same residual, same
    /// sums, to the bit.
    fn same_bits<T: WithDType, const D: usize>() {
        for (nb, t) in [(1, 1), (1, 2), (3, 7), (2, 8), (4, 9), (3, 17), (5, 40)] {
            let n = nb * D;
            let pred: Vec<T> = test_values(1 + t as u32, t * n, 1.0);
            let target: Vec<T> = test_values(2 + nb as u32, t * n, 1.0);
            let scale: Vec<T> = test_values(3, D, 1.0);
            let (mut p1, mut p2) = (pred.clone(), pred);
            let (mut s1, mut s2) = (vec![0.0; n], vec![0.0; n]);
            residual(&mut p1, &target, &scale, t, D, &mut s1);
            residual_runs::<T, D>(&mut p2, &target, &scale, t, &mut s2);
            let bits = |v: &[T]| v.iter().map(|x| x.to_f64().to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&p1),
                bits(&p2),
                "residual, D = {D}, nb = {nb}, T = {t}"
            );
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&s1), bits(&s2), "sums, D = {D}, nb = {nb}, T = {t}");
        }
    }

    #[test]
    fn fixed_dof_kernels_equal_the_general_one() {
        same_bits::<f32, 5>();
        same_bits::<f32, 6>();
        same_bits::<f32, 7>();
        same_bits::<f32, 8>();
        same_bits::<f64, 7>();
    }

    #[test]
    fn blocks_are_powers_of_two_within_the_budget() {
        assert_eq!(block_batches(400, 7, 256), 16);
        assert_eq!(block_batches(400, 7, 10), 10);
        assert_eq!(block_batches(100_000, 7, 256), 1);
        assert_eq!(block_batches(1, 1, 1 << 20), 1 << 16);
    }
}
