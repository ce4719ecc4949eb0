//! [`conv2d_sum`]: `[relu](Σ_i conv2d(x_i, w_i) + bias)` as one custom op, and its
//! one-input forms [`conv2d_fused`] and [`conv2d`].

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor, WithDType};

use super::chunk::{
    chunk_images, images_product, sum_transposed, to_matrix, weight_grad_part, Pass,
};
use super::im2col::{col2im, stacked_cols, Im2ColGeometry};
use super::{contiguous, pool, runs_custom_ops, slices_of, transposed_vec, Float};
use mpn_nn::gemm::{matmul, Mat};

/// One input of [`conv2d_sum`]: the image `x` `(B, C_in, H, W)` convolved with the kernel `w`
/// `(C_out, C_in, k_h, k_w)` at `stride` with zero `padding` (both axes; dilation 1, one group).
#[derive(Debug, Clone, Copy)]
pub struct ConvInput<'a> {
    /// The image batch `(B, C_in, H, W)`.
    pub x: &'a Tensor,
    /// The kernel `(C_out, C_in, k_h, k_w)`.
    pub w: &'a Tensor,
    /// Stride on both axes (≥ 1).
    pub stride: usize,
    /// Zero padding on both axes and sides.
    pub padding: usize,
}

/// The fused op on inputs `x_1 … x_t` (`t` = 1 or 2) and the stacked weight
/// `W = [W_1 | … | W_t | bias]` of shape `(C_out, K_1 + … + K_t + 1)`.
#[derive(Debug, Clone)]
struct SumConvOp {
    geoms: Vec<Im2ColGeometry>,
    c_out: usize,
    relu: bool,
}

impl SumConvOp {
    /// Rows of the stacked column matrix, `K_1 + … + K_t + 1` (the last one is all ones).
    fn k_total(&self) -> usize {
        self.geoms.iter().map(Im2ColGeometry::rows).sum::<usize>() + 1
    }

    /// Output pixels per image, `N`.
    fn n(&self) -> usize {
        self.geoms[0].pixels()
    }

    /// Images per chunk (see [`chunk_images`]).
    fn chunk(&self, b: usize, elem: usize, pass: Pass) -> usize {
        chunk_images(b, self.k_total(), self.n(), elem, pass)
    }

    /// The stacked column matrix `(K_total, bc·N)` of images `b0 .. b0 + bc` of every input.
    fn cols<T: Float>(&self, xs: &[&[T]], b0: usize, bc: usize) -> Vec<T> {
        let inputs: Vec<(&[T], &Im2ColGeometry)> = xs
            .iter()
            .zip(&self.geoms)
            .map(|(x, g)| (&x[b0 * g.image_len()..(b0 + bc) * g.image_len()], g))
            .collect();
        stacked_cols(&inputs, bc)
    }

    fn fwd<T: Float>(&self, xs: &[&[T]], b: usize, w: &[T]) -> candle_core::Result<Vec<T>> {
        let (c_out, n, kt) = (self.c_out, self.n(), self.k_total());
        let mut out = pool::zeroed::<T>(b * c_out * n);
        if out.is_empty() {
            return Ok(out);
        }
        let chunk = self.chunk(b, std::mem::size_of::<T>(), Pass::Forward);
        let w = Mat::rows(w, c_out, kt, kt);
        pool::map(out.chunks_mut(chunk * c_out * n).collect(), |ci, out_c| {
            let (b0, bc) = (ci * chunk, out_c.len() / (c_out * n));
            let cols = self.cols(xs, b0, bc);
            images_product(w, &cols, bc, n, self.relu, out_c)
        })?;
        Ok(out)
    }

    /// Input gradients (empty where not wanted) and `dW` `(C_out, K_total)` (if `want_w`).
    fn bwd_cpu<T: Float>(
        &self,
        xs: &[&Tensor],
        w: &Tensor,
        res: &Tensor,
        dy: &Tensor,
        want_x: &[bool],
        want_w: bool,
    ) -> candle_core::Result<(Vec<Vec<T>>, Option<Tensor>)> {
        let (c_out, n, kt) = (self.c_out, self.n(), self.k_total());
        let b = res.dim(0)?;
        let chunk = self.chunk(b, std::mem::size_of::<T>(), Pass::Backward);
        let n_chunks = b.div_ceil(chunk);
        // Wᵀ `(K_total, C_out)`; input i's part is rows row0_i .. row0_i + K_i.
        let wt: Vec<T> = transposed_vec(w)?;
        let k_inputs = kt - 1;
        let mut dxs: Vec<Vec<T>> = self
            .geoms
            .iter()
            .zip(want_x)
            .map(|(g, &want)| pool::zeroed::<T>(if want { b * g.image_len() } else { 0 }))
            .collect();
        let (res, dy) = (res.detach().contiguous()?, dy.detach().contiguous()?);
        let xs: Vec<Tensor> = xs
            .iter()
            .map(|x| x.detach().contiguous())
            .collect::<candle_core::Result<_>>()?;
        let mut guards = vec![res.storage_and_layout(), dy.storage_and_layout()];
        guards.extend(xs.iter().map(Tensor::storage_and_layout));
        let sl = slices_of::<T>(&guards)?;
        let (res, dy, xs) = (sl[0], sl[1], &sl[2..]);

        let mut per_chunk: Vec<Vec<Option<&mut [T]>>> = (0..n_chunks).map(|_| Vec::new()).collect();
        for (dx, g) in dxs.iter_mut().zip(&self.geoms) {
            if dx.is_empty() {
                per_chunk.iter_mut().for_each(|pc| pc.push(None));
            } else {
                let size = chunk * g.image_len();
                for (pc, part) in per_chunk.iter_mut().zip(dx.chunks_mut(size)) {
                    pc.push(Some(part));
                }
            }
        }
        let parts = pool::map(
            per_chunk,
            |ci, mut dx_c| -> candle_core::Result<Option<Vec<T>>> {
                let (b0, bc) = (ci * chunk, chunk.min(b - ci * chunk));
                let bn = bc * n;
                // dy' = [masked] dy of the chunk as (C_out, bc·N).
                let span = b0 * c_out * n..(b0 + bc) * c_out * n;
                let mask = self.relu.then(|| &res[span.clone()]);
                let d = to_matrix(&dy[span], mask, c_out, bc, n);
                let dm = Mat::rows(&d, c_out, bn, bn);
                let dwt = weight_grad_part(want_w, kt, dm, || self.cols(xs, b0, bc))?;
                if dx_c.iter().all(Option::is_some) {
                    // Every input wants its gradient: one matmul for all of them.
                    let mut dc = matmul(Mat::rows(&wt, k_inputs, c_out, c_out), dm)?; // (K_1 + K_2, bc·N)
                    let mut row0 = 0;
                    for (g, dx) in self.geoms.iter().zip(dx_c.iter_mut()) {
                        let rows = &mut dc[row0 * bn..(row0 + g.rows()) * bn];
                        if let Some(dx) = dx {
                            col2im(rows, bc, g, dx, false);
                        }
                        row0 += g.rows();
                    }
                } else {
                    let mut row0 = 0;
                    for (g, dx) in self.geoms.iter().zip(dx_c.iter_mut()) {
                        if let Some(dx) = dx {
                            let wt_i = Mat::rows(&wt[row0 * c_out..], g.rows(), c_out, c_out);
                            let mut dc = matmul(wt_i, dm)?; // (K_i, bc·N)
                            col2im(&mut dc, bc, g, dx, false);
                        }
                        row0 += g.rows();
                    }
                }
                Ok(dwt)
            },
        )?;
        Ok((dxs, sum_transposed(parts, (kt, c_out))?))
    }

    fn cpu_fwd_any(
        &self,
        ins: &[(&CpuStorage, &Layout)],
        w: (&CpuStorage, &Layout),
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let name = "mpn-conv2d";
        let b = self.geoms[0].batch(ins[0].1.shape())?;
        for ((_, l), g) in ins.iter().zip(&self.geoms) {
            if g.batch(l.shape())? != b {
                candle_core::bail!("{name}: inputs have different batch sizes")
            }
        }
        let g = &self.geoms[0];
        let shape = Shape::from((b, self.c_out, g.out_h(), g.out_w()));
        let out = with_float!(name, w.0.dtype(), T => {
            let xs = ins
                .iter()
                .map(|(s, l)| contiguous::<T>(s, l, name))
                .collect::<candle_core::Result<Vec<_>>>()?;
            T::to_cpu_storage_owned(self.fwd(&xs, b, contiguous::<T>(w.0, w.1, name)?)?)
        });
        Ok((out, shape))
    }

    /// Gradients of every input (`None` where not tracked) and of the stacked weight.
    fn bwd_any(
        &self,
        xs: &[&Tensor],
        w: &Tensor,
        res: &Tensor,
        dy: &Tensor,
    ) -> candle_core::Result<(Vec<Option<Tensor>>, Option<Tensor>)> {
        let want_x: Vec<bool> = xs.iter().map(|x| x.track_op()).collect();
        let want_w = w.track_op();
        let dev = candle_core::Device::Cpu;
        with_float!("mpn-conv2d", dy.dtype(), T => {
            let (dxs, dw) = self.bwd_cpu::<T>(xs, w, res, dy, &want_x, want_w)?;
            let dxs = dxs
                .into_iter()
                .zip(xs)
                .zip(&want_x)
                .map(|((v, x), &want)| {
                    want.then(|| Tensor::from_vec(v, x.shape(), &dev))
                        .transpose()
                })
                .collect::<candle_core::Result<Vec<_>>>()?;
            Ok((dxs, dw))
        })
    }
}

impl CustomOp2 for SumConvOp {
    fn name(&self) -> &'static str {
        "mpn-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.cpu_fwd_any(&[(s1, l1)], (s2, l2))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        res: &Tensor,
        dy: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (mut dxs, dw) = self.bwd_any(&[x], w, res, dy)?;
        Ok((dxs.pop().flatten(), dw))
    }
}

impl CustomOp3 for SumConvOp {
    fn name(&self) -> &'static str {
        "mpn-conv2d-sum"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.cpu_fwd_any(&[(s1, l1), (s2, l2)], (s3, l3))
    }

    fn bwd(
        &self,
        x1: &Tensor,
        x2: &Tensor,
        w: &Tensor,
        res: &Tensor,
        dy: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (dxs, dw) = self.bwd_any(&[x1, x2], w, res, dy)?;
        let mut it = dxs.into_iter();
        Ok((it.next().flatten(), it.next().flatten(), dw))
    }
}

/// `[relu](Σ_i conv2d(x_i, w_i) + bias)` for one or two inputs whose convolutions land on the
/// same output grid, in one custom op and one matmul per chunk (the column matrices of the
/// inputs are stacked, the bias is a row of ones). Output `(B, C_out, H_out, W_out)`.
/// Differentiable in every `x_i`, `w_i` and `bias` (first order: the gradients themselves are
/// not differentiable again).
///
/// For example the second half of a residual block, `relu(conv3×3(h) + conv1×1,stride 2(x) + b)`
/// (what [`super::residual_block`] fuses further).
///
/// On the CPU with f32/f64 this is the chunked im2col + matmul op of the module docs; on other
/// devices or dtypes it is the sum of candle `conv2d`s followed by the bias and the ReLU.
pub fn conv2d_sum(
    inputs: &[ConvInput<'_>],
    bias: Option<&Tensor>,
    relu: bool,
) -> candle_core::Result<Tensor> {
    if inputs.is_empty() || inputs.len() > 2 {
        candle_core::bail!("conv2d_sum: 1 or 2 inputs, got {}", inputs.len())
    }
    let mut geoms = Vec::with_capacity(inputs.len());
    let mut c_out = None;
    let mut grid = None;
    let mut batch = None;
    for inp in inputs {
        let (b, c_in, h, wd) = inp.x.dims4()?;
        let (co, c_in_w, kh, kw) = inp.w.dims4()?;
        if c_in != c_in_w {
            candle_core::bail!(
                "conv2d: input {:?} has {c_in} channels but the kernel {:?} expects {c_in_w}",
                inp.x.shape(),
                inp.w.shape()
            )
        }
        let g = Im2ColGeometry {
            channels: c_in,
            height: h,
            width: wd,
            kernel_h: kh,
            kernel_w: kw,
            stride: inp.stride,
            padding: inp.padding,
        };
        g.check()?;
        if *c_out.get_or_insert(co) != co
            || *grid.get_or_insert((g.out_h(), g.out_w())) != (g.out_h(), g.out_w())
            || *batch.get_or_insert(b) != b
        {
            candle_core::bail!("conv2d_sum: the inputs' batch, C_out or output grid differ")
        }
        geoms.push(g);
    }
    let c_out = c_out.unwrap_or(0);
    let (x0, dtype, dev) = (inputs[0].x, inputs[0].x.dtype(), inputs[0].x.device());
    if let Some(b) = bias {
        if b.dims() != [c_out] {
            candle_core::bail!("conv2d: bias {:?} should be ({c_out},)", b.shape())
        }
    }
    if !runs_custom_ops(x0) {
        let mut y = x0.zeros_like()?;
        let mut first = true;
        for inp in inputs {
            let t = inp.x.conv2d(inp.w, inp.padding, inp.stride, 1, 1)?;
            y = if first { t } else { (y + t)? };
            first = false;
        }
        if let Some(b) = bias {
            y = y.broadcast_add(&b.reshape((1, c_out, 1, 1))?)?;
        }
        return if relu { y.relu() } else { Ok(y) };
    }
    let mut parts = Vec::with_capacity(inputs.len() + 1);
    for (inp, g) in inputs.iter().zip(&geoms) {
        parts.push(inp.w.reshape((c_out, g.rows()))?);
    }
    parts.push(match bias {
        Some(b) => b.reshape((c_out, 1))?,
        None => Tensor::zeros((c_out, 1), dtype, dev)?,
    });
    let w = Tensor::cat(&parts, 1)?.contiguous()?;
    let op = SumConvOp { geoms, c_out, relu };
    match inputs {
        [a] => a.x.contiguous()?.apply_op2(&w, op),
        [a, b] => a.x.contiguous()?.apply_op3(&b.x.contiguous()?, &w, op),
        _ => candle_core::bail!("conv2d_sum: 1 or 2 inputs, got {}", inputs.len()),
    }
}

/// Options of [`conv2d_fused`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvOptions {
    /// Stride on both axes (≥ 1).
    pub stride: usize,
    /// Zero padding on both axes and sides.
    pub padding: usize,
    /// Apply a ReLU to the output (fused: no extra pass; its backward reuses the output).
    pub relu: bool,
}

impl Default for ConvOptions {
    fn default() -> Self {
        Self {
            stride: 1,
            padding: 0,
            relu: false,
        }
    }
}

/// `[relu](conv2d(x, w) + bias)`: `x` `(B, C_in, H, W)`, `w` `(C_out, C_in, k_h, k_w)`,
/// `bias` `(C_out,)` → `(B, C_out, H_out, W_out)`. [`conv2d_sum`] with one input.
pub fn conv2d_fused(
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    opt: ConvOptions,
) -> candle_core::Result<Tensor> {
    let input = ConvInput {
        x,
        w,
        stride: opt.stride,
        padding: opt.padding,
    };
    conv2d_sum(&[input], bias, opt.relu)
}

/// 2-D convolution `x (B, C_in, H, W) ⋆ w (C_out, C_in, k_h, k_w)` → `(B, C_out, H_out, W_out)`
/// with equal stride and zero padding on both axes: the same result as candle's
/// `x.conv2d(w, padding, stride, 1, 1)`, differentiable in `x` and `w`. See [`conv2d_sum`].
pub fn conv2d(
    x: &Tensor,
    w: &Tensor,
    stride: usize,
    padding: usize,
) -> candle_core::Result<Tensor> {
    let opt = ConvOptions {
        stride,
        padding,
        relu: false,
    };
    conv2d_fused(x, w, None, opt)
}
