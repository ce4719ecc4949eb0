//! The AdamW update of one parameter: candle tensor ops on any device, and for f32 on the
//! CPU three in-place passes (first moment, second moment, parameter) instead of a dozen
//! ops that each allocate a tensor.
//!
//! Each pass does, element by element, exactly the f32 arithmetic of the tensor ops
//! (candle's `tensor * c` is `x · c + 0`, `tensor + c` is `x · 1 + c`), so both give the
//! same bits.

use candle_core::{bail, CpuStorage, DType, InplaceOp2, InplaceOp3, Layout, Result, Tensor, Var};
use mpn_nn::cpu::{values, values_mut};

/// Elements per piece of a pass on candle's pool: a large parameter (the sentence map's)
/// is updated by both threads, element by element as before, so with the same bits.
const PIECE: usize = 1 << 15;

/// A moment update in place: `m ← m·β + g·(1 − β)` (first moment), or with `g²` (second).
struct Moment {
    name: &'static str,
    beta: f32,
    one_minus: f32,
    squared: bool,
}

impl InplaceOp2 for Moment {
    fn name(&self) -> &'static str {
        self.name
    }

    fn cpu_fwd(&self, m: &mut CpuStorage, lm: &Layout, g: &CpuStorage, lg: &Layout) -> Result<()> {
        let (m, g) = (values_mut(m, lm, self.name)?, values(g, lg, self.name)?);
        if m.len() != g.len() {
            bail!("{}: moment and gradient sizes differ", self.name)
        }
        mpn_nn::pool::pieces(m, PIECE, |at, m| {
            for (m, &g) in m.iter_mut().zip(&g[at..]) {
                let g = if self.squared { g * g } else { g };
                *m = (*m * self.beta + 0.0) + (g * self.one_minus + 0.0);
            }
        })
    }
}

/// `θ ← θ·(1 − lr·λ) − lr · m̂ / (√v̂ + ε)` with the bias-corrected moments `m̂ = m·scale_m`,
/// `v̂ = v·scale_v`, in place on θ.
struct Update {
    scale_m: f32,
    scale_v: f32,
    eps: f32,
    decay: f32,
    lr: f32,
}

impl InplaceOp3 for Update {
    fn name(&self) -> &'static str {
        "adamw-update"
    }

    fn cpu_fwd(
        &self,
        theta: &mut CpuStorage,
        lt: &Layout,
        m: &CpuStorage,
        lm: &Layout,
        v: &CpuStorage,
        lv: &Layout,
    ) -> Result<()> {
        let theta = values_mut(theta, lt, self.name())?;
        let (m, v) = (values(m, lm, self.name())?, values(v, lv, self.name())?);
        if theta.len() != m.len() || theta.len() != v.len() {
            bail!("{}: parameter and moment sizes differ", self.name())
        }
        mpn_nn::pool::pieces(theta, PIECE, |at, theta| {
            for ((t, &m), &v) in theta.iter_mut().zip(&m[at..]).zip(&v[at..]) {
                let update =
                    (m * self.scale_m + 0.0) / ((v * self.scale_v + 0.0).sqrt() * 1.0 + self.eps);
                *t = (*t * self.decay + 0.0) - (update * self.lr + 0.0);
            }
        })
    }
}

/// One step's constants (in f64; the passes cast them to f32 as candle's ops do).
pub(crate) struct Step {
    /// First-moment decay β₁.
    pub beta1: f64,
    /// Second-moment decay β₂.
    pub beta2: f64,
    /// Bias correction of the first moment, 1 / (1 − β₁ᵗ).
    pub scale_m: f64,
    /// Bias correction of the second moment, 1 / (1 − β₂ᵗ).
    pub scale_v: f64,
    /// Denominator fuzz ε.
    pub eps: f64,
    /// Decoupled weight decay λ.
    pub weight_decay: f64,
    /// Learning rate.
    pub lr: f64,
}

/// Updates the moments `m`, `v` and the parameter `theta` for its gradient `g`.
pub(crate) fn update(theta: &Var, m: &Var, v: &Var, g: &Tensor, s: &Step) -> Result<()> {
    if in_place_applies([theta.as_tensor(), m.as_tensor(), v.as_tensor(), g]) {
        in_place(theta.as_tensor(), m.as_tensor(), v.as_tensor(), g, s)
    } else {
        with_tensor_ops(theta, m, v, g, s)
    }
}

/// Whether the in-place passes apply: f32 CPU tensors, all contiguous.
fn in_place_applies(ts: [&Tensor; 4]) -> bool {
    ts.iter()
        .all(|t| t.device().is_cpu() && t.dtype() == DType::F32 && t.is_contiguous())
}

/// The update as candle tensor ops (any device and dtype).
fn with_tensor_ops(theta: &Var, m: &Var, v: &Var, g: &Tensor, s: &Step) -> Result<()> {
    let next_m = ((m.as_tensor() * s.beta1)? + (g * (1.0 - s.beta1))?)?;
    let next_v = ((v.as_tensor() * s.beta2)? + (g.sqr()? * (1.0 - s.beta2))?)?;
    let update = ((&next_m * s.scale_m)? / ((&next_v * s.scale_v)?.sqrt()? + s.eps)?)?;
    let decayed = (theta.as_tensor() * (1.0 - s.lr * s.weight_decay))?;
    theta.set(&(decayed - (update * s.lr)?)?)?;
    m.set(&next_m)?;
    v.set(&next_v)
}

/// The update as three in-place passes: `m`, then `v`, then `theta` (f32, CPU, contiguous).
fn in_place(theta: &Tensor, m: &Tensor, v: &Tensor, g: &Tensor, s: &Step) -> Result<()> {
    // candle's affine casts its two constants to the tensor's dtype: so do these.
    let f = |x: f64| x as f32;
    m.inplace_op2(
        g,
        &Moment {
            name: "adamw-first-moment",
            beta: f(s.beta1),
            one_minus: f(1.0 - s.beta1),
            squared: false,
        },
    )?;
    v.inplace_op2(
        g,
        &Moment {
            name: "adamw-second-moment",
            beta: f(s.beta2),
            one_minus: f(1.0 - s.beta2),
            squared: true,
        },
    )?;
    theta.inplace_op3(
        m,
        v,
        &Update {
            scale_m: f(s.scale_m),
            scale_v: f(s.scale_v),
            eps: f(s.eps),
            decay: f(1.0 - s.lr * s.weight_decay),
            lr: f(s.lr),
        },
    )
}

#[cfg(test)]
mod tests {
    use candle_core::Device;

    use super::*;

    /// Bits of a tensor's values.
    fn bits(t: &Tensor) -> Vec<u32> {
        t.flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .map(|v| v.into_iter().map(f32::to_bits).collect())
            .unwrap_or_default()
    }

    /// Both ways, several steps in a row from the same state, give the same bits; the
    /// values include zeros of both signs, tiny and large gradients.
    #[test]
    fn in_place_passes_equal_the_tensor_ops() -> Result<()> {
        let dev = Device::Cpu;
        // Past one piece, so that the passes run on the pool too.
        let n = 2 * PIECE + 1000;
        let draw = |seed: u64, scale: f64| -> Result<Tensor> {
            let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
            let v: Vec<f32> = (0..n)
                .map(|i| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    let u = (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
                    match i % 50 {
                        0 => 0.0,
                        1 => -0.0,
                        2 => (u * 1e-30) as f32,
                        3 => (u * 1e6) as f32,
                        _ => (u * scale) as f32,
                    }
                })
                .collect();
            Tensor::from_vec(v, n, &dev)
        };
        let theta0 = draw(1, 1.0)?;
        let (a, b) = (
            [
                Var::from_tensor(&theta0)?,
                Var::zeros(n, DType::F32, &dev)?,
                Var::zeros(n, DType::F32, &dev)?,
            ],
            [
                Var::from_tensor(&theta0)?,
                Var::zeros(n, DType::F32, &dev)?,
                Var::zeros(n, DType::F32, &dev)?,
            ],
        );
        for t in 1..=4 {
            let g = draw(10 + t, 0.1)?;
            let s = Step {
                beta1: 0.9,
                beta2: 0.999,
                scale_m: 1.0 / (1.0 - 0.9f64.powi(t as i32)),
                scale_v: 1.0 / (1.0 - 0.999f64.powi(t as i32)),
                eps: 1e-8,
                weight_decay: 0.01,
                lr: 3e-4 * t as f64,
            };
            with_tensor_ops(&a[0], &a[1], &a[2], &g, &s)?;
            update(&b[0], &b[1], &b[2], &g, &s)?;
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(bits(x.as_tensor()), bits(y.as_tensor()), "step {t}");
            }
        }
        // `update` took the in-place passes.
        assert!(in_place_applies([
            b[0].as_tensor(),
            b[1].as_tensor(),
            b[2].as_tensor(),
            &draw(0, 1.0)?
        ]));
        assert_ne!(bits(b[0].as_tensor()), bits(&theta0));
        Ok(())
    }
}
