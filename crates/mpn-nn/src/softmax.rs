//! [`softmax_last_dim`]: candle's softmax over the last dimension (its values, bit for bit)
//! with the softmax's own backward pass.
//!
//! candle's composed softmax (`max`, `sub`, `exp`, `sum`, `div`) puts five nodes in the
//! graph, and their backward passes square the broadcast denominator, compare every input
//! with the row maximum and zero-fill a gradient per node, all over the full tensor. The
//! softmax's Jacobian needs none of that: `dx = p ⊙ (g − Σ g ⊙ p)` per row. Here the values
//! are candle's and one custom op carries that gradient. The values come from one pass per
//! row on the pool's threads (candle's composition runs each node over the whole tensor on
//! one thread) with candle's arithmetic: the row maximum, `exp(x − max)` by the same `exp`,
//! the sum by candle's own row-sum kernel, then the quotients.

use candle_core::{CpuStorage, CustomOp2, DType, Layout, Shape, Tensor, D};

use crate::pool;

/// Rows per piece of the backward pass on the [`pool`].
const ROWS_PER_PIECE: usize = 256;

/// The identity on the softmax values `p` (its second input), whose backward pass gives
/// its first input `x` the softmax's gradient.
struct SoftmaxGrad;

impl CustomOp2 for SoftmaxGrad {
    fn name(&self) -> &'static str {
        "mpn-softmax"
    }

    fn cpu_fwd(
        &self,
        _s1: &CpuStorage,
        _l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        crate::cpu::copied(s2, l2, self.name())
    }

    fn bwd(
        &self,
        x: &Tensor,
        p: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        if !x.track_op() {
            return Ok((None, None));
        }
        let n = p.dim(D::Minus1)?.max(1);
        let mut d = grad
            .detach()
            .contiguous()?
            .flatten_all()?
            .to_vec1::<f32>()?;
        crate::cpu::with_f32(p, self.name(), |pv| {
            if pv.len() != d.len() {
                candle_core::bail!(
                    "mpn-softmax: gradient of {} values for {}",
                    d.len(),
                    pv.len()
                )
            }
            let pieces: Vec<_> = d.chunks_mut(n * ROWS_PER_PIECE).collect();
            pool::map(pieces, |i, piece| {
                let p0 = i * n * ROWS_PER_PIECE;
                let rows = piece.chunks_exact_mut(n).zip(pv[p0..].chunks_exact(n));
                for (g, p) in rows {
                    let dot: f32 = g.iter().zip(p).map(|(g, p)| *g * *p).sum();
                    for (g, p) in g.iter_mut().zip(p) {
                        *g = *p * (*g - dot);
                    }
                }
                Ok(())
            })
        })?;
        Ok((Some(Tensor::from_vec(d, x.shape(), x.device())?), None))
    }
}

/// `softmax(x)` over the last dimension: the values of `candle_nn::ops::softmax(x, D::Minus1)`
/// bit for bit; on the CPU with f32 and a tracked `x`, its gradient by the softmax's
/// Jacobian in one op (see the module docs). Other devices and dtypes take candle's.
pub fn softmax_last_dim(x: &Tensor) -> candle_core::Result<Tensor> {
    if !(x.device().is_cpu() && x.dtype() == DType::F32) || x.dims().last() == Some(&0) {
        return candle_nn::ops::softmax(x, D::Minus1);
    }
    let n = x.dim(D::Minus1)?;
    let p = crate::cpu::with_f32(x, "mpn-softmax", |v| softmax_rows(v, n))?;
    let p = Tensor::from_vec(p, x.shape(), x.device())?;
    if x.track_op() {
        x.apply_op2(&p, SoftmaxGrad)
    } else {
        Ok(p)
    }
}

/// candle's softmax of each row of `n` values of `x`, bit for bit (see the module docs), in
/// pieces of rows on the [`pool`].
fn softmax_rows(x: &[f32], n: usize) -> candle_core::Result<Vec<f32>> {
    let mut p = pool::zeroed::<f32>(x.len());
    let pieces: Vec<_> = p.chunks_mut(n * ROWS_PER_PIECE).collect();
    pool::map(pieces, |i, piece| {
        let rows = piece
            .chunks_exact_mut(n)
            .zip(x[i * n * ROWS_PER_PIECE..].chunks_exact(n));
        for (p, x) in rows {
            let max = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            for (p, x) in p.iter_mut().zip(x) {
                *p = (*x - max).exp();
            }
            let sum = crate::cpu::candle_row_sum(p);
            for p in p.iter_mut() {
                *p /= sum;
            }
        }
        Ok(())
    })?;
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::bits;
    use crate::SeededNormal;
    use candle_core::Device;

    #[test]
    fn values_are_candles_and_the_gradient_is_the_jacobians() -> candle_core::Result<()> {
        let mut normal = SeededNormal::new(6);
        let dev = Device::Cpu;
        // Rows of several pieces, a single column, and values far from zero.
        for (rows, n, scale) in [(3, 5, 1.0), (2048, 144, 4.0), (7, 1, 1.0), (600, 9, 60.0)] {
            let x = normal.var(0f32, scale, (rows, n), &dev)?;
            let ours = softmax_last_dim(&x)?;
            let theirs = candle_nn::ops::softmax(&x, D::Minus1)?;
            assert_eq!(bits(&ours), bits(&theirs), "values ({rows}, {n})");
            let w = normal.randn(0f32, 1., (rows, n), &dev)?;
            let ga = (&ours * &w)?.sum_all()?.backward()?;
            let gb = (&theirs * &w)?.sum_all()?.backward()?;
            let (a, b) = (ga.get(&x).unwrap(), gb.get(&x).unwrap());
            let err = (a - b)?.abs()?.max_all()?.to_scalar::<f32>()?;
            let size = b.abs()?.max_all()?.to_scalar::<f32>()?;
            assert!(
                err <= 1e-5 * size.max(1e-3),
                "gradient ({rows}, {n}): {err} of {size}"
            );
        }
        // Without a tracked input the values are candle's and no op is added.
        let x = normal.randn(0f32, 1., (4, 6), &dev)?;
        let (a, b) = (
            softmax_last_dim(&x)?,
            candle_nn::ops::softmax(&x, D::Minus1)?,
        );
        assert_eq!(
            a.flatten_all()?.to_vec1::<f32>()?,
            b.flatten_all()?.to_vec1::<f32>()?
        );
        Ok(())
    }
}
