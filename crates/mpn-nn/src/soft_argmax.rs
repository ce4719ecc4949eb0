//! [`spatial_soft_argmax`] (Levine et al. 2016): per channel, a softmax over the positions
//! of a feature map, the expected image coordinates under it, and the channel's mean.
//!
//! Composed of candle's ops it is a dozen graph nodes (reshapes, the softmax, a product
//! with the coordinate grid, the mean, a `cat`), and their backward passes each zero-fill
//! and add a gradient of the whole map. Its gradient is one pass per channel:
//! `dx_q = p_q · (g_x·u_q + g_y·v_q − (g_x·E[u] + g_y·E[v])) + g_mean / (h·w)`, with `p`
//! the softmax, `(u_q, v_q)` the coordinates of position `q`, `(E[u], E[v])` the expected
//! coordinates and `g` the output gradient. Here the values are candle's (computed on the
//! detached input) and one custom op carries that gradient.

use candle_core::{CpuStorage, CustomOp3, DType, Layout, Shape, Tensor};

use crate::pool;

/// Channels per piece of the backward pass on the [`pool`].
const CHANNELS_PER_PIECE: usize = 128;

/// Coordinate of index `i` of `n` in `[−1, 1]` (0 for a single index).
fn coord(i: usize, n: usize) -> f32 {
    if n > 1 {
        2.0 * i as f32 / (n - 1) as f32 - 1.0
    } else {
        0.0
    }
}

/// `(B, C, h, w)` → `(B, 3·C)`: for each channel, the expected `x` and `y` (in `[−1, 1]`)
/// under the softmax over its `h × w` positions, interleaved `[x₀, y₀, x₁, y₁, …]`, then
/// the `C` channel means. On the CPU with f32 and a tracked `x`, the backward pass is one op
/// (see the module docs); the values are always those of the candle composition.
pub fn spatial_soft_argmax(x: &Tensor) -> candle_core::Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    let fused = x.device().is_cpu() && x.dtype() == DType::F32 && x.track_op();
    if !fused {
        return Ok(composed(x)?.0);
    }
    let (features, p) = composed(&x.detach())?;
    x.contiguous()?.apply_op3(
        &features.contiguous()?,
        &p.contiguous()?,
        SoftArgmaxGrad { h, w },
    )
}

/// The features and the softmax `p` `(B, C, h·w)`, by candle's ops.
fn composed(x: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
    let (b, c, h, w) = x.dims4()?;
    let flat = x.reshape((b, c, h * w))?;
    let p = crate::softmax_last_dim(&flat)?;
    let mut grid = Vec::with_capacity(h * w * 2);
    for yi in 0..h {
        for xi in 0..w {
            grid.push(coord(xi, w));
            grid.push(coord(yi, h));
        }
    }
    let grid = Tensor::from_vec(grid, (h * w, 2), x.device())?.to_dtype(x.dtype())?;
    // (B·C, h·w) @ (h·w, 2) → (B, C, 2) → (B, 2·C)
    let xy = p
        .reshape((b * c, h * w))?
        .matmul(&grid)?
        .reshape((b, 2 * c))?;
    let mean = flat.mean(2)?;
    Ok((Tensor::cat(&[xy, mean], 1)?, p))
}

/// The identity on the features (its second input), whose backward pass gives the map
/// `x` (its first) the soft-argmax's gradient from the softmax `p` (its third).
struct SoftArgmaxGrad {
    h: usize,
    w: usize,
}

impl CustomOp3 for SoftArgmaxGrad {
    fn name(&self) -> &'static str {
        "mpn-spatial-soft-argmax"
    }

    fn cpu_fwd(
        &self,
        _s1: &CpuStorage,
        _l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        _s3: &CpuStorage,
        _l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        crate::cpu::copied(s2, l2, self.name())
    }

    fn bwd(
        &self,
        x: &Tensor,
        features: &Tensor,
        p: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (b, c, h, w) = x.dims4()?;
        let n = h * w;
        if (h, w) != (self.h, self.w) || grad.dims() != [b, 3 * c] {
            candle_core::bail!(
                "{}: gradient {:?} for {:?}",
                self.name(),
                grad.shape(),
                x.shape()
            )
        }
        let grid: Vec<(f32, f32)> = (0..n).map(|q| (coord(q % w, w), coord(q / w, h))).collect();
        let mut dx = vec![0f32; b * c * n];
        crate::cpu::with_f32(grad, self.name(), |g| {
            crate::cpu::with_f32(features, self.name(), |f| {
                crate::cpu::with_f32(p, self.name(), |p| {
                    let pieces: Vec<_> = dx.chunks_mut(n * CHANNELS_PER_PIECE).collect();
                    pool::map(pieces, |i, piece| {
                        let ch0 = i * CHANNELS_PER_PIECE;
                        for (k, d) in piece.chunks_exact_mut(n).enumerate() {
                            let (bi, ci) = ((ch0 + k) / c, (ch0 + k) % c);
                            let row = bi * 3 * c;
                            let (gx, gy) = (g[row + 2 * ci], g[row + 2 * ci + 1]);
                            let gm = g[row + 2 * c + ci] / n as f32;
                            let dot = gx * f[row + 2 * ci] + gy * f[row + 2 * ci + 1];
                            let pr = &p[(ch0 + k) * n..(ch0 + k + 1) * n];
                            for ((d, p), (u, v)) in d.iter_mut().zip(pr).zip(&grid) {
                                *d = *p * (gx * *u + gy * *v - dot) + gm;
                            }
                        }
                        Ok(())
                    })
                })
            })
        })?;
        Ok((
            Some(Tensor::from_vec(dx, x.shape(), x.device())?),
            None,
            None,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SeededNormal;
    use candle_core::Device;

    use crate::cpu::bits;

    #[test]
    fn values_are_the_compositions_and_the_gradient_agrees_with_candles() -> candle_core::Result<()>
    {
        let mut normal = SeededNormal::new(5);
        let dev = Device::Cpu;
        // The paper's last feature map (several pieces), a non-square one, a single pixel.
        for (b, c, h, w, scale) in [(32, 64, 12, 12, 3.0), (3, 5, 4, 7, 1.0), (2, 3, 1, 1, 1.0)] {
            let x = normal.var(0f32, scale, (b, c, h, w), &dev)?;
            let ours = spatial_soft_argmax(&x)?;
            // Reference: candle's own ops all the way (its softmax included).
            let flat = x.reshape((b, c, h * w))?;
            let p = candle_nn::ops::softmax(&flat, candle_core::D::Minus1)?;
            let grid: Vec<f32> = (0..h * w)
                .flat_map(|q| [coord(q % w, w), coord(q / w, h)])
                .collect();
            let grid = Tensor::from_vec(grid, (h * w, 2), &dev)?;
            let xy = p
                .reshape((b * c, h * w))?
                .matmul(&grid)?
                .reshape((b, 2 * c))?;
            let theirs = Tensor::cat(&[xy, flat.mean(2)?], 1)?;
            assert_eq!(bits(&ours), bits(&theirs), "values ({b}, {c}, {h}, {w})");
            let r = normal.randn(0f32, 1., (b, 3 * c), &dev)?;
            let ga = (&ours * &r)?.sum_all()?.backward()?;
            let gb = (&theirs * &r)?.sum_all()?.backward()?;
            let (a, t) = (ga.get(&x).unwrap(), gb.get(&x).unwrap());
            let err = (a - t)?.abs()?.max_all()?.to_scalar::<f32>()?;
            let size = t.abs()?.max_all()?.to_scalar::<f32>()?;
            assert!(
                err <= 1e-5 * size.max(1e-3),
                "gradient ({b}, {c}, {h}, {w}): {err} of {size}"
            );
        }
        // A strong peak at (row 1, column 3) of a 4 × 4 map: x = 1, y = −1/3.
        let mut v = vec![0f32; 16];
        v[4 + 3] = 50.0;
        let f = spatial_soft_argmax(&Tensor::from_vec(v, (1, 1, 4, 4), &dev)?)?.to_vec2::<f32>()?;
        assert!(
            (f[0][0] - 1.0).abs() < 1e-3 && (f[0][1] + 1.0 / 3.0).abs() < 1e-3,
            "{f:?}"
        );
        Ok(())
    }
}
