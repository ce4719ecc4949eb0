//! The residual pass of a block: the forward product becomes the weighted residual in
//! place, and the squared errors are summed per row.
//!
//! Every kernel here does the same arithmetic in the same order (so gives the same bits):
//! per element `e = p − y`, then `e²` added to one of two accumulators per row (even and odd
//! steps, each in step order) and `p ← c_d · e`; no fused multiply-add. The kernels differ
//! only in how they walk the two layouts: the forward product is (T, nb·D), the target
//! (nb, T, D), so each (step, batch element) is a run of D contiguous values in both, but
//! the runs of one step are adjacent in the product and T · D apart in the target.

use candle_core::WithDType;

/// Time steps per chunk of the fixed-D kernels: each batch element's target is read as one
/// stretch of `STEPS · D` values before the next one's (long stretches suit the hardware
/// prefetcher), while the chunk's rows of the product stay in the L2 cache.
const STEPS: usize = 128;

/// An element type of the fused op, with its fastest residual pass on this CPU.
pub(crate) trait Residual: WithDType {
    /// Overwrites `pred` (T, nb·D) with `scale_d · (pred − target)` and stores Σ_t (pred −
    /// target)² per row in `sums` (nb·D), D = `scale.len()`; `target` is (nb, T, D).
    fn residual_pass(
        pred: &mut [Self],
        target: &[Self],
        scale: &[Self],
        t: usize,
        sums: &mut [f64],
    );
}

impl Residual for f64 {
    fn residual_pass(pred: &mut [f64], target: &[f64], scale: &[f64], t: usize, sums: &mut [f64]) {
        portable(pred, target, scale, t, sums)
    }
}

impl Residual for f32 {
    fn residual_pass(pred: &mut [f32], target: &[f32], scale: &[f32], t: usize, sums: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if avx512::residual_runs(pred, target, scale, t, sums) {
            return;
        }
        portable(pred, target, scale, t, sums)
    }
}

/// The portable kernels: the robot's 7 DOFs (and its neighbours) get one with D known at
/// compile time.
fn portable<T: WithDType>(pred: &mut [T], target: &[T], scale: &[T], t: usize, sums: &mut [f64]) {
    match scale.len() {
        5 => residual_runs::<T, 5>(pred, target, scale, t, sums),
        6 => residual_runs::<T, 6>(pred, target, scale, t, sums),
        7 => residual_runs::<T, 7>(pred, target, scale, t, sums),
        8 => residual_runs::<T, 8>(pred, target, scale, t, sums),
        d => residual(pred, target, scale, t, d, sums),
    }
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
/// The loop takes [`STEPS`] steps of every batch element in turn, and the even/odd
/// accumulators of a batch element stay in registers for those steps.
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

/// [`residual_runs`] for f32 on CPUs with AVX-512 (F and VL), D from 5 to 8: each run of D
/// values is one 8-lane vector, read and written with a D-lane mask, instead of two
/// overlapping 4-lane vectors.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx512 {
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_mask_storeu_ps, _mm256_maskz_loadu_ps, _mm256_mul_ps,
        _mm256_setzero_ps, _mm256_storeu_ps, _mm256_sub_ps,
    };

    use super::STEPS;

    /// Runs the kernel and returns true where the CPU has the features and the shapes fit
    /// (D = `scale.len()`); returns false, touching nothing, otherwise.
    pub(super) fn residual_runs(
        pred: &mut [f32],
        target: &[f32],
        scale: &[f32],
        t: usize,
        sums: &mut [f64],
    ) -> bool {
        let (d, n) = (scale.len(), sums.len());
        let usable = (5..=8).contains(&d)
            && n % d == 0
            && pred.len() == t * n
            && target.len() == t * n
            && std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512vl");
        if usable {
            // SAFETY: the CPU has the two features the kernel is compiled for.
            unsafe { kernel(pred, target, scale, t, sums) };
        }
        usable
    }

    /// The mask of the first `min(len, 8)` lanes.
    fn first(len: usize) -> u8 {
        ((1u16 << len.min(8)) - 1) as u8
    }

    /// The first (up to 8) values of `x`, zero-padded.
    #[target_feature(enable = "avx512f,avx512vl")]
    fn load(x: &[f32]) -> __m256 {
        // SAFETY: reads only the lanes under the mask, which lie in `x`.
        unsafe { _mm256_maskz_loadu_ps(first(x.len()), x.as_ptr()) }
    }

    /// Writes the first (up to 8) lanes of `v` to `x`.
    #[target_feature(enable = "avx512f,avx512vl")]
    fn store(x: &mut [f32], v: __m256) {
        // SAFETY: writes only the lanes under the mask, which lie in `x`.
        unsafe { _mm256_mask_storeu_ps(x.as_mut_ptr(), first(x.len()), v) }
    }

    /// The 8 lanes of `v`.
    #[target_feature(enable = "avx512f,avx512vl")]
    fn lanes(v: __m256) -> [f32; 8] {
        let mut out = [0.0; 8];
        // SAFETY: writes the 8 values of `out`.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), v) };
        out
    }

    #[target_feature(enable = "avx512f,avx512vl")]
    fn kernel(pred: &mut [f32], target: &[f32], scale: &[f32], t: usize, sums: &mut [f64]) {
        let (d, n) = (scale.len(), sums.len());
        let c = load(scale);
        // The run of `p` from `at` becomes c ⊙ (p − y), and (p − y)² is added to `acc`.
        let run = |p: &mut [f32], at: usize, y: &[f32], acc: &mut __m256| {
            let p = &mut p[at..at + d];
            let e = _mm256_sub_ps(load(p), load(y));
            store(p, _mm256_mul_ps(c, e));
            *acc = _mm256_add_ps(*acc, _mm256_mul_ps(e, e));
        };
        // Per batch element: the even- and odd-step accumulators. The walk below is
        // `residual_runs`'s; shared as one generic function, it slowed the portable kernel.
        let mut acc = vec![[_mm256_setzero_ps(); 2]; n / d];
        for (t0, rows) in (0..t).step_by(STEPS).zip(pred.chunks_mut(STEPS * n)) {
            let steps = STEPS.min(t - t0);
            for (bi, a) in acc.iter_mut().enumerate() {
                let y = &target[(bi * t + t0) * d..(bi * t + t0 + steps) * d];
                let [mut even, mut odd] = *a;
                let mut at = bi * d;
                // Chunks start on even steps ([`STEPS`] is even): pairs are (even, odd).
                let pairs = y.chunks_exact(2 * d);
                let tail = pairs.remainder();
                for y in pairs {
                    run(rows, at, &y[..d], &mut even);
                    at += n;
                    run(rows, at, &y[d..], &mut odd);
                    at += n;
                }
                if !tail.is_empty() {
                    run(rows, at, tail, &mut even);
                }
                *a = [even, odd];
            }
        }
        for (a, row_sums) in acc.iter().zip(sums.chunks_exact_mut(d)) {
            let (even, odd) = (lanes(a[0]), lanes(a[1]));
            for (j, s) in row_sums.iter_mut().enumerate() {
                *s = f64::from(even[j]) + f64::from(odd[j]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::block::test_values;

    /// A residual pass on given data: (product, sums).
    type Kernel<'a, T> = &'a dyn Fn(&mut [T], &mut [f64]);

    /// The portable fixed-D kernel and the type's pass on this CPU against the general
    /// kernel on the same data: same residual, same sums, to the bit.
    fn same_bits<T: Residual, const D: usize>() {
        // Past [`STEPS`] too: full and partial chunks, with an odd number of steps.
        for (nb, t) in [
            (1, 1),
            (1, 2),
            (3, 7),
            (2, 8),
            (4, 9),
            (5, 40),
            (2, 256),
            (3, 293),
        ] {
            let n = nb * D;
            let pred: Vec<T> = test_values(1 + t as u32, t * n, 1.0);
            let target: Vec<T> = test_values(2 + nb as u32, t * n, 1.0);
            let scale: Vec<T> = test_values(3, D, 1.0);
            let mut general = pred.clone();
            let mut general_sums = vec![0.0; n];
            residual(&mut general, &target, &scale, t, D, &mut general_sums);
            let fixed =
                |p: &mut [T], s: &mut [f64]| residual_runs::<T, D>(p, &target, &scale, t, s);
            let fastest = |p: &mut [T], s: &mut [f64]| T::residual_pass(p, &target, &scale, t, s);
            let kernels: [(&str, Kernel<'_, T>); 2] =
                [("portable", &fixed), ("dispatched", &fastest)];
            for (name, kernel) in kernels {
                let (mut p, mut s) = (pred.clone(), vec![0.0; n]);
                kernel(&mut p, &mut s);
                let bits = |v: &[T]| v.iter().map(|x| x.to_f64().to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&general),
                    bits(&p),
                    "{name} residual, D = {D}, nb = {nb}, T = {t}"
                );
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&general_sums),
                    bits(&s),
                    "{name} sums, D = {D}, nb = {nb}, T = {t}"
                );
            }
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
}
