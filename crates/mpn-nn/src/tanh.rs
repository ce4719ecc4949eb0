//! [`tanh`]: candle's `Tensor::tanh`, bit for bit on glibc, but vectorised.
//!
//! candle's CPU `tanh` calls the C library's `tanhf` once per value. On glibc that is the
//! fdlibm `tanhf` (through fdlibm's `expm1f`), a scalar function with branches on the range
//! of its argument. [`tanhf`] below is the same arithmetic — every constant, operation and
//! rounding in the same order — written without branches, each range's result computed and
//! the right one selected, so that the loop over a tensor vectorises (and is compiled again
//! for AVX-512 and for AVX2, picked at run time). It gives glibc's result for every one of
//! the 2³² `f32` inputs (checked exhaustively on this project's machines; the tests check a
//! sample of every binade and the range boundaries), so a network whose activation is
//! `tanh` computes the same values as before, on every machine, whatever its C library.
//!
//! The backward pass is candle's own formula for `tanh`, `0 − g·(t·t − 1)`, in one pass.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};

use crate::pool;

// fdlibm's constants, by their bit patterns.
const LN2_HI: f32 = f32::from_bits(0x3f31_7180);
const LN2_LO: f32 = f32::from_bits(0x3717_f7d1);
const INVLN2: f32 = f32::from_bits(0x3fb8_aa3b);
const Q1: f32 = f32::from_bits(0xbd08_8889);
const Q2: f32 = f32::from_bits(0x3ad0_0d01);
const Q3: f32 = f32::from_bits(0xb8a6_70cd);
const Q4: f32 = f32::from_bits(0x3686_7e54);
const Q5: f32 = f32::from_bits(0xb457_edbb);

/// Values per piece of work on the pool (small tensors stay on the calling thread).
const PIECE: usize = 1 << 14;

/// `v` truncated toward zero, as C's float → int conversion, for `|v| < 2²²` (the only
/// values used; other lanes give some value): rounded to nearest by adding 1.5·2²³, then
/// moved one step toward zero where that rounded away from it. No saturating conversion,
/// which would keep the loop from vectorising.
#[inline(always)]
fn trunc_i32(v: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0;
    let r = ((v + MAGIC).to_bits() as i32).wrapping_sub(0x4b40_0000);
    let rf = r as f32;
    if v >= 0.0 && rf > v {
        r - 1
    } else if v < 0.0 && rf < v {
        r + 1
    } else {
        r
    }
}

/// `y · 2^k` by adding `k` to the exponent field, as fdlibm does.
#[inline(always)]
fn scale(y: f32, k: i32) -> f32 {
    f32::from_bits(y.to_bits().wrapping_add((k as u32).wrapping_shl(23)))
}

/// fdlibm's `expm1f` for the arguments `tanhf` passes it (finite, below 27·ln 2 in
/// magnitude where negative and below 88.7 where positive); larger ones are not handled.
#[inline(always)]
fn expm1f(x: f32) -> f32 {
    let bits = x.to_bits();
    let hx = bits & 0x7fff_ffff;
    let neg = bits >> 31 != 0;
    // Argument reduction x = k·ln 2 + r, where |x| > ln 2 / 2.
    let reduce = hx > 0x3eb1_7218;
    let near = hx < 0x3f85_1592; // |x| < 1.5 ln 2: k = ±1
    let kg = trunc_i32(INVLN2 * x + if neg { -0.5 } else { 0.5 });
    let kr = if near {
        if neg {
            -1
        } else {
            1
        }
    } else {
        kg
    };
    let tk = kr as f32;
    let hi = if near {
        if neg {
            x + LN2_HI
        } else {
            x - LN2_HI
        }
    } else {
        x - tk * LN2_HI
    };
    let lo = if near {
        if neg {
            -LN2_LO
        } else {
            LN2_LO
        }
    } else {
        tk * LN2_LO
    };
    let xb = hi - lo;
    let cb = (hi - xb) - lo;
    let k = if reduce { kr } else { 0 };
    let xr = if reduce { xb } else { x };
    let c = if reduce { cb } else { 0.0 };
    // The primary range.
    let hfx = 0.5 * xr;
    let hxs = xr * hfx;
    let r1 = 1.0 + hxs * (Q1 + hxs * (Q2 + hxs * (Q3 + hxs * (Q4 + hxs * Q5))));
    let t = 3.0 - r1 * hfx;
    let e0 = hxs * ((r1 - t) / (6.0 - xr * t));
    // Every reconstruction, then the one for this k.
    let r_k0 = xr - (xr * e0 - hxs);
    let e = (xr * (e0 - c) - c) - hxs;
    let r_km1 = 0.5 * (xr - e) - 0.5;
    let r_k1 = if xr < -0.25 {
        -2.0 * (e - (xr + 0.5))
    } else {
        1.0 + 2.0 * (xr - e)
    };
    let r_far = scale(1.0 - (e - xr), k) - 1.0;
    // 2^-k from its exponent field; 1 − 2^-k is exact for the k < 23 that use it (fdlibm
    // builds it as the bits 0x3f800000 − (0x1000000 >> k)).
    let p2 = f32::from_bits(((0x7f - k) as u32).wrapping_shl(23));
    let r_lo = scale((1.0 - p2) - (e - xr), k);
    let r_hi = scale((xr - (e + p2)) + 1.0, k);
    let r = if k == 0 {
        r_k0
    } else if k == -1 {
        r_km1
    } else if k == 1 {
        r_k1
    } else if k <= -2 || k > 56 {
        r_far
    } else if k < 23 {
        r_lo
    } else {
        r_hi
    };
    // |x| < 2^-25: x itself.
    if hx < 0x3300_0000 {
        x
    } else {
        r
    }
}

/// fdlibm's `tanhf` (glibc's), without branches.
#[inline(always)]
pub fn tanhf(x: f32) -> f32 {
    let jx = x.to_bits() as i32;
    let ix = jx & 0x7fff_ffff;
    let ax = x.abs();
    let big = ix >= 0x3f80_0000; // |x| ≥ 1
    let t = expm1f(if big { 2.0 * ax } else { -2.0 * ax });
    let z = if big {
        1.0 - 2.0 / (t + 2.0)
    } else {
        -t / (t + 2.0)
    };
    // |x| ≥ 22: ±(1 − tiny), which rounds to ±1.
    let z = if ix >= 0x41b0_0000 { 1.0 - 1.0e-30 } else { z };
    let z = if jx >= 0 { z } else { -z };
    // |x| < 2^-55 (zeros included): x·(1 + x).
    let z = if ix < 0x2400_0000 { x * (1.0 + x) } else { z };
    if ix >= 0x7f80_0000 {
        // ±∞ → ±1, NaN → NaN.
        if jx >= 0 {
            1.0 / x + 1.0
        } else {
            1.0 / x - 1.0
        }
    } else {
        z
    }
}

/// [`tanhf`] of every value, in place. The AVX-512 version is taken only on CPUs with the
/// Ice Lake set of AVX-512 extensions (multiversion's rule, which avoids the older parts
/// whose clock drops under 512-bit code); the lanes compute the same bits on every path.
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2"))]
fn tanh_in_place(xs: &mut [f32]) {
    for v in xs.iter_mut() {
        *v = tanhf(*v);
    }
}

/// candle's gradient of `tanh` from its output `t` and the output gradient `g`, in place
/// over `g`: `0 − g·(t·t − 1)` (its `sum_grad.sub(grad · (t.sqr() − 1))` on a zero sum).
fn tanh_grad_in_place(g: &mut [f32], t: &[f32]) {
    for (g, t) in g.iter_mut().zip(t) {
        *g = 0.0 - *g * (*t * *t + -1.0);
    }
}

/// The custom op (CPU, f32).
struct Tanh;

impl CustomOp1 for Tanh {
    fn name(&self) -> &'static str {
        "mpn-tanh"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let mut out = crate::cpu::values(s, l, self.name())?.to_vec();
        pool::pieces(&mut out, PIECE, |_, p| tanh_in_place(p))?;
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }

    fn bwd(&self, _x: &Tensor, t: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let mut d = g.detach().contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        crate::cpu::with_f32(t, "mpn-tanh", |t| {
            if t.len() != d.len() {
                candle_core::bail!("mpn-tanh: gradient of {} values for {}", d.len(), t.len())
            }
            pool::pieces(&mut d, PIECE, |start, p| {
                tanh_grad_in_place(p, &t[start..start + p.len()])
            })
        })?;
        Ok(Some(Tensor::from_vec(d, g.shape(), g.device())?))
    }
}

/// `tanh(x)`, the same values and gradients as candle's `x.tanh()` on glibc (see the
/// module docs), vectorised for f32 on the CPU; other dtypes and devices take candle's.
pub fn tanh(x: &Tensor) -> candle_core::Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op1(Tanh)
    } else {
        x.tanh()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SeededNormal;

    /// Inputs from every binade of both signs (a few mantissas each), the range limits of
    /// fdlibm's branches and their neighbours, zeros, infinities and NaN.
    fn inputs() -> Vec<f32> {
        let mut v = Vec::new();
        for exp in 0u32..256 {
            for m in [
                0u32, 1, 0x2a_aaab, 0x40_0000, 0x55_5555, 0x7f_fffe, 0x7f_ffff,
            ] {
                let bits = exp << 23 | m;
                v.push(f32::from_bits(bits));
                v.push(f32::from_bits(bits | 0x8000_0000));
            }
        }
        for edge in [
            0x2400_0000u32, // 2^-55
            0x3300_0000,    // expm1f: 2^-25
            0x3eb1_7218,    // expm1f: ln 2 / 2
            0x3f80_0000,    // 1
            0x3f85_1592,    // expm1f: 1.5 ln 2
            0x41b0_0000,    // 22
            0x4195_b844,    // expm1f: 27 ln 2
        ] {
            for d in 0..64u32 {
                for bits in [edge.wrapping_add(d), edge.wrapping_sub(d)] {
                    v.push(f32::from_bits(bits));
                    v.push(-f32::from_bits(bits));
                }
            }
        }
        // A dense stretch where activations live.
        v.extend((-40_000..40_000).map(|i| i as f32 * 1.0e-4));
        v
    }

    #[test]
    fn matches_the_c_library_tanhf() {
        // Rust's f32::tanh calls the C library; on glibc that is fdlibm's tanhf.
        if !cfg!(all(target_os = "linux", target_env = "gnu")) {
            return;
        }
        let xs = inputs();
        let mut ours = xs.clone();
        tanh_in_place(&mut ours);
        for (x, y) in xs.iter().zip(&ours) {
            let want = x.tanh();
            assert!(
                y.to_bits() == want.to_bits() || (y.is_nan() && want.is_nan()),
                "tanh({x:e}) [{:#010x}]: {y:e}, the C library gives {want:e}",
                x.to_bits()
            );
        }
    }

    /// Every one of the 2³² inputs against the C library (about half a minute on two
    /// cores): `cargo test --release -p mpn-nn -- --ignored every_f32`.
    #[test]
    #[ignore = "exhaustive, run by hand on a glibc machine"]
    fn every_f32_matches_the_c_library_tanhf() {
        let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
        let bad: u64 = std::thread::scope(|s| {
            let workers: Vec<_> = (0..threads as u32)
                .map(|w| {
                    s.spawn(move || {
                        let mut bad = 0u64;
                        let mut hi = w;
                        while hi <= 0xffff {
                            let xs: Vec<f32> = (0..=0xffffu32)
                                .map(|lo| f32::from_bits(hi << 16 | lo))
                                .collect();
                            let mut ys = xs.clone();
                            tanh_in_place(&mut ys);
                            for (x, y) in xs.iter().zip(&ys) {
                                let want = x.tanh();
                                if y.to_bits() != want.to_bits() && !(y.is_nan() && want.is_nan()) {
                                    bad += 1;
                                }
                            }
                            hi += threads as u32;
                        }
                        bad
                    })
                })
                .collect();
            workers
                .into_iter()
                .map(|h| h.join().unwrap_or(u64::MAX))
                .sum()
        });
        assert_eq!(bad, 0, "inputs whose tanh differs from the C library's");
    }

    #[test]
    fn the_scalar_and_vector_paths_agree() {
        let xs = inputs();
        let mut ours = xs.clone();
        tanh_in_place(&mut ours);
        for (x, y) in xs.iter().zip(&ours) {
            assert!(
                tanhf(*x).to_bits() == y.to_bits() || y.is_nan(),
                "tanh({x:e})"
            );
        }
    }

    #[test]
    fn op_equals_candles_tanh_values_and_gradients() -> candle_core::Result<()> {
        let mut normal = SeededNormal::new(7);
        let dev = candle_core::Device::Cpu;
        // Large enough for several pieces on the pool, plus a small one.
        for n in [7usize, 3 * PIECE + 5] {
            let x = normal.var(0f32, 2.0, n, &dev)?;
            let r = normal.randn(0f32, 1.0, n, &dev)?;
            let ours = tanh(&x)?;
            let theirs = x.tanh()?;
            let same = |a: &Tensor, b: &Tensor| -> candle_core::Result<bool> {
                let (a, b) = (a.to_vec1::<f32>()?, b.to_vec1::<f32>()?);
                Ok(a.iter().zip(&b).all(|(a, b)| a.to_bits() == b.to_bits()))
            };
            if cfg!(all(target_os = "linux", target_env = "gnu")) {
                assert!(same(&ours, &theirs)?, "values, n = {n}");
            }
            let ga = (&ours * &r)?.sum_all()?.backward()?;
            let gb = (&theirs * &r)?.sum_all()?.backward()?;
            let (ga, gb) = (ga.get(&x).unwrap(), gb.get(&x).unwrap());
            if cfg!(all(target_os = "linux", target_env = "gnu")) {
                assert!(same(ga, gb)?, "gradients, n = {n}");
            }
            // A strided input is made contiguous first; f64 takes candle's own.
            let m = normal.randn(0f32, 1.0, (3, 5), &dev)?;
            let (a, b) = (tanh(&m.t()?)?, m.t()?.tanh()?);
            assert_eq!(a.dims(), &[5, 3]);
            let d = (a - b)?.abs()?.max_all()?.to_scalar::<f32>()?;
            assert!(d <= f32::EPSILON, "transposed: {d}");
            let m64 = m.to_dtype(candle_core::DType::F64)?;
            assert_eq!(tanh(&m64)?.dtype(), candle_core::DType::F64);
        }
        Ok(())
    }
}
