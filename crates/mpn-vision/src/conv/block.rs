//! [`residual_block`]: a whole residual block (conv1 + ReLU, then conv2 + 1×1 shortcut +
//! biases + ReLU) as one custom op that keeps `h` for its backward pass.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor, WithDType};

use super::chunk::{
    chunk_images, images_product, sum_transposed, to_matrix, weight_grad_part, Pass,
};
use super::gemm::{matmul, Mat};
use super::im2col::{col2im, stacked_cols, Im2ColGeometry};
use super::sum::{conv2d_fused, conv2d_sum, ConvInput, ConvOptions};
use super::{contiguous, pool, runs_custom_ops, slices_of, transposed_vec, Float};

/// The whole residual block as one custom op on `(x, [W1 | b1] ⧺ [W2 | Ws | b2 + bs])`; see
/// [`residual_block`].
#[derive(Debug)]
struct BlockOp {
    /// conv1 on `x`: 3×3, stride 2, padding 1.
    g1: Im2ColGeometry,
    /// conv2 on `h`: 3×3, stride 1, padding 1.
    g2: Im2ColGeometry,
    /// shortcut on `x`: 1×1, stride 2, no padding.
    gs: Im2ColGeometry,
    c: usize,
    /// `h = relu(conv1(x) + b1)` of the forward pass, `(B, C, H', W')`, for the backward pass.
    h: std::sync::Mutex<Option<Tensor>>,
}

impl BlockOp {
    fn n(&self) -> usize {
        self.g1.pixels()
    }

    /// Rows of conv1's stacked columns `[im2col(x); 1]`.
    fn k1(&self) -> usize {
        self.g1.rows() + 1
    }

    /// Rows of the second matmul's stacked columns `[im2col(h); im2col₁ₓ₁(x); 1]`.
    fn k2(&self) -> usize {
        self.g2.rows() + self.gs.rows() + 1
    }

    /// Images per chunk, sized by the larger of the two column matrices.
    fn chunk(&self, b: usize, elem: usize, pass: Pass) -> usize {
        chunk_images(b, self.k1().max(self.k2()), self.n(), elem, pass)
    }

    fn cols1<T: Float>(&self, x: &[T], bc: usize) -> Vec<T> {
        stacked_cols(&[(x, &self.g1)], bc)
    }

    fn cols2<T: Float>(&self, h: &[T], x: &[T], bc: usize) -> Vec<T> {
        stacked_cols(&[(h, &self.g2), (x, &self.gs)], bc)
    }

    fn fwd<T: Float>(&self, x: &[T], b: usize, w: &[T]) -> candle_core::Result<Vec<T>> {
        let (c, n, k1, k2) = (self.c, self.n(), self.k1(), self.k2());
        let img = self.g1.image_len();
        let mut out = pool::zeroed::<T>(b * c * n);
        let mut h = pool::zeroed::<T>(b * c * n);
        let dev = candle_core::Device::Cpu;
        if !out.is_empty() {
            let chunk = self.chunk(b, std::mem::size_of::<T>(), Pass::Forward);
            let w1 = Mat::rows(&w[..c * k1], c, k1, k1);
            let w2 = Mat::rows(&w[c * k1..], c, k2, k2);
            let chunks = out
                .chunks_mut(chunk * c * n)
                .zip(h.chunks_mut(chunk * c * n));
            pool::map(chunks.collect(), |ci, (out_c, h_c)| {
                let (b0, bc) = (ci * chunk, out_c.len() / (c * n));
                let x_c = &x[b0 * img..(b0 + bc) * img];
                images_product(w1, &self.cols1(x_c, bc), bc, n, true, h_c)?;
                images_product(w2, &self.cols2(h_c, x_c, bc), bc, n, true, out_c)
            })?;
        }
        let h = Tensor::from_vec(h, (b, c, self.g1.out_h(), self.g1.out_w()), &dev)?;
        if let Ok(mut slot) = self.h.lock() {
            *slot = Some(h);
        }
        Ok(out)
    }

    /// `dx` (empty unless wanted) and the flat weight gradient (if wanted).
    #[allow(clippy::too_many_arguments)]
    fn bwd_cpu<T: Float>(
        &self,
        x: &Tensor,
        h: &Tensor,
        w: &Tensor,
        res: &Tensor,
        dy: &Tensor,
        want_x: bool,
        want_w: bool,
    ) -> candle_core::Result<(Vec<T>, Option<Tensor>)> {
        let (c, n, k1, k2) = (self.c, self.n(), self.k1(), self.k2());
        let (r1, r2, rs) = (self.g1.rows(), self.g2.rows(), self.gs.rows());
        let img = self.g1.image_len();
        let b = x.dim(0)?;
        let chunk = self.chunk(b, std::mem::size_of::<T>(), Pass::Backward);
        let n_chunks = b.div_ceil(chunk);
        // Transposed weights without the bias column, for the input gradients.
        let w = w.detach();
        let w1 = w.narrow(0, 0, c * k1)?.reshape((c, k1))?;
        let w2 = w.narrow(0, c * k1, c * k2)?.reshape((c, k2))?;
        let w1t: Vec<T> = transposed_vec(&w1.narrow(1, 0, r1)?)?;
        let w2t: Vec<T> = transposed_vec(&w2.narrow(1, 0, r2 + rs)?)?;
        let (w1t, w2t) = (Mat::rows(&w1t, r1, c, c), Mat::rows(&w2t, r2 + rs, c, c));
        let mut dx = pool::zeroed::<T>(if want_x { b * img } else { 0 });
        let dx_chunks: Vec<Option<&mut [T]>> = if want_x {
            dx.chunks_mut(chunk * img).map(Some).collect()
        } else {
            (0..n_chunks).map(|_| None).collect()
        };
        let ts: Vec<Tensor> = [x, h, res, dy]
            .iter()
            .map(|t| t.detach().contiguous())
            .collect::<candle_core::Result<_>>()?;
        let guards: Vec<_> = ts.iter().map(Tensor::storage_and_layout).collect();
        let sl = slices_of::<T>(&guards)?;
        let (x, h, res, dy) = (sl[0], sl[1], sl[2], sl[3]);
        let per = c * n;
        let parts = pool::map(dx_chunks, |ci, mut dx_c| {
            let (b0, bc) = (ci * chunk, chunk.min(b - ci * chunk));
            let bn = bc * n;
            let x_c = &x[b0 * img..(b0 + bc) * img];
            let span = b0 * per..(b0 + bc) * per;
            let (h_c, res_c, dy_c) = (&h[span.clone()], &res[span.clone()], &dy[span]);
            // Second matmul: y = relu(W2 @ [cols(h); cols(x); 1]).
            let d2 = to_matrix(dy_c, Some(res_c), c, bc, n);
            let d2 = Mat::rows(&d2, c, bn, bn);
            let dw2t = weight_grad_part(want_w, k2, d2, || self.cols2(h_c, x_c, bc))?;
            let dc = matmul(w2t, d2)?; // (K2 + Ks, bc·N)
            let mut dh = vec![T::default(); bc * per];
            col2im(&dc[..r2 * bn], bc, &self.g2, &mut dh, false);
            if let Some(dx_c) = dx_c.as_deref_mut() {
                col2im(&dc[r2 * bn..], bc, &self.gs, dx_c, false);
            }
            // First matmul: h = relu(W1 @ [cols(x); 1]).
            let d1 = to_matrix(&dh, Some(h_c), c, bc, n);
            let d1 = Mat::rows(&d1, c, bn, bn);
            let dw1t = weight_grad_part(want_w, k1, d1, || self.cols1(x_c, bc))?;
            if let Some(dx_c) = dx_c.as_deref_mut() {
                let dc = matmul(w1t, d1)?; // (K1 − 1, bc·N)
                col2im(&dc, bc, &self.g1, dx_c, false);
            }
            Ok((dw1t, dw2t))
        })?;
        let dw = if want_w {
            let (p1, p2): (Vec<_>, Vec<_>) = parts.into_iter().unzip();
            let d1 = sum_transposed(p1, (k1, c))?;
            let d2 = sum_transposed(p2, (k2, c))?;
            match (d1, d2) {
                (Some(d1), Some(d2)) => {
                    Some(Tensor::cat(&[d1.flatten_all()?, d2.flatten_all()?], 0)?)
                }
                _ => None,
            }
        } else {
            None
        };
        Ok((dx, dw))
    }
}

impl CustomOp2 for BlockOp {
    fn name(&self) -> &'static str {
        "mpn-residual-block"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let b = self.g1.batch(l1.shape())?;
        let shape = Shape::from((b, self.c, self.g1.out_h(), self.g1.out_w()));
        let name = self.name();
        let out = with_float!(name, s1.dtype(), T => {
            let x = contiguous::<T>(s1, l1, name)?;
            T::to_cpu_storage_owned(self.fwd(x, b, contiguous::<T>(s2, l2, name)?)?)
        });
        Ok((out, shape))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        res: &Tensor,
        dy: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (want_x, want_w) = (x.track_op(), w.track_op());
        if !want_x && !want_w {
            return Ok((None, None));
        }
        // Kept (not taken) so that a second backward pass over the same graph works too.
        let h = self.h.lock().ok().and_then(|h| h.clone()).ok_or_else(|| {
            candle_core::Error::Msg("mpn-residual-block: no forward state".into())
        })?;
        let dev = candle_core::Device::Cpu;
        with_float!(self.name(), dy.dtype(), T => {
            let (dx, dw) = self.bwd_cpu::<T>(x, &h, w, res, dy, want_x, want_w)?;
            let dx = if want_x {
                Some(Tensor::from_vec(dx, x.shape(), &dev)?)
            } else {
                None
            };
            Ok((dx, dw))
        })
    }
}

/// The weights of one residual block (candle conv layout).
#[derive(Debug, Clone, Copy)]
pub struct BlockWeights<'a> {
    /// conv1 (3×3, stride 2, padding 1): `(C, C_in, 3, 3)`.
    pub w1: &'a Tensor,
    /// conv1 bias `(C,)`.
    pub b1: &'a Tensor,
    /// conv2 (3×3, stride 1, padding 1): `(C, C, 3, 3)`.
    pub w2: &'a Tensor,
    /// conv2 bias `(C,)`.
    pub b2: &'a Tensor,
    /// shortcut (1×1, stride 2): `(C, C_in, 1, 1)`.
    pub ws: &'a Tensor,
    /// shortcut bias `(C,)`.
    pub bs: &'a Tensor,
}

/// The residual block `relu(conv2(h) + b2 + shortcut(x) + bs)` with
/// `h = relu(conv1(x) + b1)`: `x` `(B, C_in, H, W)` → `(B, C, ⌈H/2⌉, ⌈W/2⌉)`.
///
/// On the CPU with f32/f64 this is one custom op: per chunk of images, conv1's matmul, the
/// ReLU, and one matmul for conv2 + shortcut + biases, with `h` kept for the backward pass
/// (which runs the same chunks in reverse). `x` gets one gradient, `h` never enters candle's
/// graph. Elsewhere it is [`conv2d_fused`] followed by [`conv2d_sum`].
pub fn residual_block(x: &Tensor, wt: BlockWeights<'_>) -> candle_core::Result<Tensor> {
    let (_, c_in, h, w) = x.dims4()?;
    let c = wt.w1.dim(0)?;
    for (name, t, want) in [
        ("w1", wt.w1, vec![c, c_in, 3, 3]),
        ("w2", wt.w2, vec![c, c, 3, 3]),
        ("ws", wt.ws, vec![c, c_in, 1, 1]),
        ("b1", wt.b1, vec![c]),
        ("b2", wt.b2, vec![c]),
        ("bs", wt.bs, vec![c]),
    ] {
        if t.dims() != want.as_slice() {
            candle_core::bail!(
                "residual_block: {name} is {:?}, expected {want:?}",
                t.shape()
            )
        }
    }
    let geo = |channels, height, width, k, stride, padding| Im2ColGeometry {
        channels,
        height,
        width,
        kernel_h: k,
        kernel_w: k,
        stride,
        padding,
    };
    let g1 = geo(c_in, h, w, 3, 2, 1);
    g1.check()?;
    let (oh, ow) = (g1.out_h(), g1.out_w());
    let g2 = geo(c, oh, ow, 3, 1, 1);
    let gs = geo(c_in, h, w, 1, 2, 0);
    if !runs_custom_ops(x) {
        let o = ConvOptions {
            stride: 2,
            padding: 1,
            relu: true,
        };
        let hh = conv2d_fused(x, wt.w1, Some(wt.b1), o)?;
        let inputs = [
            ConvInput {
                x: &hh,
                w: wt.w2,
                stride: 1,
                padding: 1,
            },
            ConvInput {
                x,
                w: wt.ws,
                stride: 2,
                padding: 0,
            },
        ];
        return conv2d_sum(&inputs, Some(&(wt.b2 + wt.bs)?), true);
    }
    let w1 = Tensor::cat(&[wt.w1.reshape((c, g1.rows()))?, wt.b1.reshape((c, 1))?], 1)?;
    let w2 = Tensor::cat(
        &[
            wt.w2.reshape((c, g2.rows()))?,
            wt.ws.reshape((c, gs.rows()))?,
            (wt.b2 + wt.bs)?.reshape((c, 1))?,
        ],
        1,
    )?;
    let flat = Tensor::cat(&[w1.flatten_all()?, w2.flatten_all()?], 0)?;
    let op = BlockOp {
        g1,
        g2,
        gs,
        c,
        h: std::sync::Mutex::new(None),
    };
    x.contiguous()?.apply_op2(&flat, op)
}
