//! [`relu_max`]: `y.relu()?.max(1)?` on a `(B, T, F)` tensor — an n-gram bank's
//! activation and max-over-time pooling — as one op.
//!
//! candle's backward pass of that pair broadcasts the maxima back over `T`, compares, casts
//! the mask, multiplies, then does the same for the ReLU, each step over the whole
//! `(B, T, F)` tensor through its strided element-wise path and into a zero-filled
//! gradient. Here the values come from the same comparisons as candle's (the first of equal
//! maxima, `f32::max` for the ReLU), and the gradient is one pass with candle's arithmetic:
//! `0 + (0 + [r = m]·g)·[y ≥ 0]`, where `r` is the ReLU's output and `m` the maximum, so
//! that ties share the gradient as they do in candle.

use candle_core::{CpuStorage, CustomOp1, DType, Layout, Shape, Tensor};

/// The maxima over dimension 1 of `relu(y)` for `y` `(B, T, F)`: `(B, F)`, the same values
/// and gradient as candle's `y.relu()?.max(1)?`. On the CPU with f32 this is one op (see
/// the module docs); elsewhere it is candle's pair.
pub fn relu_max(y: &Tensor) -> candle_core::Result<Tensor> {
    let (_, t, _) = y.dims3()?;
    if t == 0 {
        candle_core::bail!("relu_max: nothing to pool over in {:?}", y.shape())
    }
    if y.device().is_cpu() && y.dtype() == DType::F32 {
        y.contiguous()?.apply_op1(ReluMax)
    } else {
        y.relu()?.max(1)
    }
}

/// candle's ReLU of one value (its `UnaryOpT` for `Relu` on f32).
#[inline(always)]
fn relu(v: f32) -> f32 {
    v.max(0f32)
}

/// Per `(b, f)`, the maximum of `relu(y[b, ·, f])` as candle's reduction takes it: the
/// first value, replaced by each later one that is larger.
fn maxima(y: &[f32], (b, t, f): (usize, usize, usize)) -> Vec<f32> {
    let mut out = Vec::with_capacity(b * f);
    for bi in 0..b {
        let plane = &y[bi * t * f..(bi + 1) * t * f];
        let mut m: Vec<f32> = plane[..f].iter().map(|&v| relu(v)).collect();
        for row in plane.chunks_exact(f).skip(1) {
            for (m, &v) in m.iter_mut().zip(row) {
                let r = relu(v);
                if *m < r {
                    *m = r;
                }
            }
        }
        out.extend(m);
    }
    out
}

struct ReluMax;

impl CustomOp1 for ReluMax {
    fn name(&self) -> &'static str {
        "mpn-relu-max"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, t, f) = l.shape().dims3()?;
        let y = crate::cpu::values(s, l, self.name())?;
        Ok((CpuStorage::F32(maxima(y, (b, t, f))), Shape::from((b, f))))
    }

    fn bwd(&self, y: &Tensor, m: &Tensor, g: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let (b, t, f) = y.dims3()?;
        let g = g.detach().contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let m = m.detach().contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        if g.len() != b * f || m.len() != b * f {
            candle_core::bail!(
                "mpn-relu-max: gradient of {} values for ({b}, {f})",
                g.len()
            )
        }
        let d = crate::cpu::with_f32(y, self.name(), |y| {
            let mut d = Vec::with_capacity(y.len());
            for (bi, plane) in y.chunks_exact(t * f).enumerate() {
                let (g, m) = (&g[bi * f..(bi + 1) * f], &m[bi * f..(bi + 1) * f]);
                for row in plane.chunks_exact(f) {
                    d.extend(row.iter().zip(g).zip(m).map(|((&v, &g), &m)| {
                        let at_max = f32::from(u8::from(relu(v) == m));
                        let kept = f32::from(u8::from(v >= 0.0));
                        0.0 + (0.0 + at_max * g) * kept
                    }));
                }
            }
            Ok(d)
        })?;
        Ok(Some(Tensor::from_vec(d, (b, t, f), y.device())?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::bits;
    use crate::SeededNormal;

    #[test]
    fn values_and_gradient_are_candles_bit_for_bit() -> candle_core::Result<()> {
        let mut normal = SeededNormal::new(3);
        let dev = candle_core::Device::Cpu;
        for (b, t, f) in [(32usize, 29usize, 32usize), (3, 1, 5), (2, 7, 1)] {
            // Rounded to quarters so that ties (and exact zeros) occur, with negative rows
            // where every position's ReLU is 0 and all of them share the maximum.
            let y = (normal.randn(0f32, 1.0, (b, t, f), &dev)? * 4.0)?.round()?;
            let y = (y / 4.0)?;
            let y = candle_core::Var::from_tensor(&y)?;
            let r = normal.randn(0f32, 1.0, (b, f), &dev)?;
            let ours = relu_max(&y)?;
            let theirs = y.relu()?.max(1)?;
            assert_eq!(ours.dims(), &[b, f]);
            assert_eq!(bits(&ours), bits(&theirs), "values at ({b}, {t}, {f})");
            let ga = (&ours * &r)?.sum_all()?.backward()?;
            let gb = (&theirs * &r)?.sum_all()?.backward()?;
            let (ga, gb) = (ga.get(&y).expect("ours"), gb.get(&y).expect("candle's"));
            assert_eq!(bits(ga), bits(gb), "gradients at ({b}, {t}, {f})");
            assert!(
                ga.abs()?.sum_all()?.to_scalar::<f32>()? > 0.0,
                "some gradient flows"
            );
        }
        Ok(())
    }

    #[test]
    fn other_dtypes_take_candles_pair_and_bad_shapes_are_errors() -> candle_core::Result<()> {
        let mut normal = SeededNormal::new(4);
        let dev = candle_core::Device::Cpu;
        let y = normal.randn(0f64, 1.0, (2, 3, 4), &dev)?;
        let a = relu_max(&y)?.to_vec2::<f64>()?;
        let b = y.relu()?.max(1)?.to_vec2::<f64>()?;
        assert_eq!(a, b);
        let flat = Tensor::zeros((2, 3), DType::F32, &dev)?;
        assert!(relu_max(&flat).is_err());
        let empty = Tensor::zeros((2, 0, 3), DType::F32, &dev)?;
        let e = relu_max(&empty).unwrap_err().to_string();
        assert!(e.contains("relu_max"), "{e}");
        Ok(())
    }
}
