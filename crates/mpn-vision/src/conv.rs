//! Fast 2-D convolution for candle's CPU backend: im2col + one matmul, as a custom op.
//!
//! candle 0.11's CPU `conv2d` — and even more its backward pass, which goes through
//! `conv_transpose2d` and a transposed `conv2d` — runs far below the speed of its matmul.
//! [`conv2d`] computes the same convolution as
//!
//! ```text
//! cols = im2col(x)                         (K = C_in·k_h·k_w, B·N),  N = H_out·W_out
//! y    = W.reshape(C_out, K) @ cols         (C_out, B·N)  → reordered to (B, C_out, H_out, W_out)
//! ```
//!
//! in one candle [`CustomOp2`] whose backward pass is
//!
//! ```text
//! dW = (cols @ dy'ᵀ)ᵀ      dx = col2im(Wᵀ @ dy')      with dy' = dy as (C_out, B·N)
//! ```
//!
//! using the column matrix kept from the forward pass. The large intermediates (`cols`,
//! `Wᵀ @ dy'`) never enter candle's autograd graph, so there is no extra zero-fill/accumulate
//! pass over them. The matmuls are candle's (gemm, multi-threaded); im2col and col2im are
//! parallelised with rayon over (row, image) blocks and (image, channel) planes.
//!
//! [`conv2d_cnhw`] is the same operation on activations stored channel-major, `(C, B, H, W)`:
//! there `W @ cols` already *is* the output and `dy` already is `dy'`, which saves two copies
//! per convolution. [`crate::ResidualEncoder`] keeps its activations in that layout.
//!
//! [`Im2Col`] and [`Col2Im`] are also exposed as differentiable custom ops (each the other's
//! backward pass). Only the CPU device is implemented (f32 and f64); elsewhere [`conv2d`]
//! falls back to candle's `conv2d`.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, CustomOp3, DType, Layout, Shape, Tensor, WithDType};
use rayon::prelude::*;

/// Memory layout of a 4-D activation tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActLayout {
    /// `(B, C, H, W)`, candle's (and PyTorch's) convention.
    Nchw,
    /// `(C, B, H, W)`: channel-major, what the matmul of im2col produces directly.
    Cnhw,
}

/// Geometry of an im2col / col2im transform (dilation 1, one group).
///
/// The column matrix of `B` images has shape `(C·k_h·k_w, B·H_out·W_out)`: row
/// `r = c·k_h·k_w + i·k_w + j`, column `b·N + oh·W_out + ow` holds
/// `x[b, c, oh·stride + i − padding, ow·stride + j − padding]` (zero outside the image).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Im2ColGeometry {
    /// Input channels `C`.
    pub channels: usize,
    /// Input height `H`.
    pub height: usize,
    /// Input width `W`.
    pub width: usize,
    /// Kernel height `k_h`.
    pub kernel_h: usize,
    /// Kernel width `k_w`.
    pub kernel_w: usize,
    /// Stride (both axes).
    pub stride: usize,
    /// Zero padding (both axes, both sides).
    pub padding: usize,
    /// Layout of the image tensor `x` (the column matrix layout is always the same).
    pub layout: ActLayout,
}

impl Im2ColGeometry {
    /// Output height `(H + 2p − k_h) / s + 1`.
    pub fn out_h(&self) -> usize {
        (self.height + 2 * self.padding - self.kernel_h) / self.stride + 1
    }

    /// Output width `(W + 2p − k_w) / s + 1`.
    pub fn out_w(&self) -> usize {
        (self.width + 2 * self.padding - self.kernel_w) / self.stride + 1
    }

    /// Rows of the column matrix, `K = C·k_h·k_w`.
    pub fn rows(&self) -> usize {
        self.channels * self.kernel_h * self.kernel_w
    }

    /// Multiply–adds ×2 of a convolution with `c_out` filters over `batch` images.
    pub fn flops(&self, batch: usize, c_out: usize) -> f64 {
        2.0 * (batch * c_out * self.rows() * self.out_h() * self.out_w()) as f64
    }

    fn check(&self) -> candle_core::Result<()> {
        if self.stride == 0 || self.kernel_h == 0 || self.kernel_w == 0 {
            candle_core::bail!("im2col: stride and kernel must be positive, got {self:?}")
        }
        if self.height + 2 * self.padding < self.kernel_h
            || self.width + 2 * self.padding < self.kernel_w
        {
            candle_core::bail!("im2col: kernel larger than the padded input, {self:?}")
        }
        Ok(())
    }

    /// `(B, C, H, W)` dims of `x` in its layout, as `(b, c, h, w)`.
    fn image_dims(&self, shape: &Shape) -> candle_core::Result<(usize, usize, usize, usize)> {
        let (d0, d1, h, w) = shape.dims4()?;
        let (b, c) = match self.layout {
            ActLayout::Nchw => (d0, d1),
            ActLayout::Cnhw => (d1, d0),
        };
        if (c, h, w) != (self.channels, self.height, self.width) {
            candle_core::bail!("im2col: image {shape:?} does not match {self:?}")
        }
        Ok((b, c, h, w))
    }

    /// Index of the `(image bi, channel c)` plane in `x`.
    fn plane(&self, bi: usize, c: usize, b: usize) -> usize {
        match self.layout {
            ActLayout::Nchw => bi * self.channels + c,
            ActLayout::Cnhw => c * b + bi,
        }
    }

    fn image_shape(&self, b: usize) -> Shape {
        match self.layout {
            ActLayout::Nchw => Shape::from((b, self.channels, self.height, self.width)),
            ActLayout::Cnhw => Shape::from((self.channels, b, self.height, self.width)),
        }
    }
}

/// Element types the custom ops support.
trait Float: WithDType + Copy + Send + Sync + std::ops::AddAssign + Default {}
impl Float for f32 {}
impl Float for f64 {}

/// The contiguous slice of a CPU storage, or an error.
fn contiguous<'a, T: Float>(
    s: &'a CpuStorage,
    l: &Layout,
    op: &str,
) -> candle_core::Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&s.as_slice::<T>()?[a..b]),
        None => candle_core::bail!("{op}: input must be contiguous"),
    }
}

/// Output columns `ow` whose input column `ow·s + j − p` lies inside `0..w`, as `lo..hi`.
fn valid_cols(w: usize, ow_n: usize, j: usize, s: usize, p: usize) -> (usize, usize) {
    let lo = p.saturating_sub(j).div_ceil(s).min(ow_n);
    let hi = if w + p > j {
        ((w + p - j - 1) / s + 1).min(ow_n)
    } else {
        0
    };
    (lo, hi.max(lo))
}

/// im2col of `b` images into the `(K, B·N)` column matrix.
fn im2col_kernel<T: Float>(x: &[T], b: usize, g: &Im2ColGeometry) -> Vec<T> {
    let (h, w, kh, kw, s, p) = (
        g.height, g.width, g.kernel_h, g.kernel_w, g.stride, g.padding,
    );
    let (oh_n, ow_n) = (g.out_h(), g.out_w());
    let n = oh_n * ow_n;
    let mut cols = vec![T::default(); b * g.rows() * n];
    if n == 0 || h * w == 0 {
        return cols;
    }
    cols.par_chunks_mut(n).enumerate().for_each(|(rb, dst)| {
        let (r, bi) = (rb / b, rb % b);
        let c = r / (kh * kw);
        let i = (r / kw) % kh;
        let j = r % kw;
        let plane = &x[g.plane(bi, c, b) * h * w..][..h * w];
        let (lo, hi) = valid_cols(w, ow_n, j, s, p);
        if lo == hi {
            return;
        }
        let iw0 = lo * s + j - p;
        for (oh, drow) in dst.chunks_exact_mut(ow_n).enumerate() {
            let ih = oh * s + i;
            if ih < p || ih - p >= h {
                continue; // padding row: stays zero
            }
            let src = &plane[(ih - p) * w..][..w];
            if s == 1 {
                drow[lo..hi].copy_from_slice(&src[iw0..iw0 + (hi - lo)]);
            } else {
                for (d, v) in drow[lo..hi].iter_mut().zip(src[iw0..].iter().step_by(s)) {
                    *d = *v;
                }
            }
        }
    });
    cols
}

/// col2im of the `(K, B·N)` column matrix into `b` images, summing overlapping patches.
fn col2im_kernel<T: Float>(cols: &[T], b: usize, g: &Im2ColGeometry) -> Vec<T> {
    let (h, w, kh, kw, s, p) = (
        g.height, g.width, g.kernel_h, g.kernel_w, g.stride, g.padding,
    );
    let (oh_n, ow_n) = (g.out_h(), g.out_w());
    let n = oh_n * ow_n;
    let mut x = vec![T::default(); b * g.channels * h * w];
    if h * w == 0 || n == 0 {
        return x;
    }
    x.par_chunks_mut(h * w).enumerate().for_each(|(pi, plane)| {
        let (bi, c) = match g.layout {
            ActLayout::Nchw => (pi / g.channels, pi % g.channels),
            ActLayout::Cnhw => (pi % b, pi / b),
        };
        for i in 0..kh {
            for j in 0..kw {
                let r = c * kh * kw + i * kw + j;
                let src = &cols[(r * b + bi) * n..][..n];
                let (lo, hi) = valid_cols(w, ow_n, j, s, p);
                if lo == hi {
                    continue;
                }
                let iw0 = lo * s + j - p;
                for (oh, srow) in src.chunks_exact(ow_n).enumerate() {
                    let ih = oh * s + i;
                    if ih < p || ih - p >= h {
                        continue;
                    }
                    let drow = &mut plane[(ih - p) * w..][..w];
                    if s == 1 {
                        for (d, v) in drow[iw0..iw0 + (hi - lo)].iter_mut().zip(&srow[lo..hi]) {
                            *d += *v;
                        }
                    } else {
                        for (d, v) in drow[iw0..].iter_mut().step_by(s).zip(&srow[lo..hi]) {
                            *d += *v;
                        }
                    }
                }
            }
        }
    });
    x
}

/// Runs `f` on the contiguous CPU data of `t`.
fn with_slice<T: Float, R>(t: &Tensor, f: impl FnOnce(&[T]) -> R) -> candle_core::Result<R> {
    let t = t.contiguous()?;
    let (st, l) = t.storage_and_layout();
    match &*st {
        candle_core::Storage::Cpu(cs) => Ok(f(contiguous::<T>(cs, l, "mpn-conv")?)),
        _ => candle_core::bail!("mpn-conv: CPU tensors only"),
    }
}

/// Dispatches a generic kernel over the f32/f64 CPU storages of one or two operands.
macro_rules! dispatch {
    ($name:expr, $s:expr, $l:expr, |$x:ident| $body:expr) => {
        match $s {
            CpuStorage::F32(_) => {
                let $x = contiguous::<f32>($s, $l, $name)?;
                CpuStorage::F32($body)
            }
            CpuStorage::F64(_) => {
                let $x = contiguous::<f64>($s, $l, $name)?;
                CpuStorage::F64($body)
            }
            _ => candle_core::bail!("{}: unsupported dtype {:?}", $name, $s.dtype()),
        }
    };
}

/// `im2col` as a differentiable candle op: images (in [`Im2ColGeometry::layout`]) →
/// the `(C·k_h·k_w, B·H_out·W_out)` column matrix. Its backward pass is [`Col2Im`].
/// CPU only, f32/f64.
#[derive(Debug, Clone, Copy)]
pub struct Im2Col(pub Im2ColGeometry);

/// `col2im`, the adjoint of [`Im2Col`]: `(C·k_h·k_w, B·H_out·W_out)` → images, summing
/// overlapping patches. Its backward pass is [`Im2Col`]. CPU only, f32/f64.
#[derive(Debug, Clone, Copy)]
pub struct Col2Im(pub Im2ColGeometry);

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "mpn-im2col"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = &self.0;
        g.check()?;
        let (b, ..) = g.image_dims(l.shape())?;
        let shape = Shape::from((g.rows(), b * g.out_h() * g.out_w()));
        let out = dispatch!("mpn-im2col", s, l, |x| im2col_kernel(x, b, g));
        Ok((out, shape))
    }

    fn bwd(&self, _: &Tensor, _: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1(Col2Im(self.0))?))
    }
}

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "mpn-col2im"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = &self.0;
        g.check()?;
        let (r, bn) = l.shape().dims2()?;
        let n = g.out_h() * g.out_w();
        if r != g.rows() || n == 0 || bn % n != 0 {
            candle_core::bail!("col2im: input {:?} does not match {g:?}", l.shape())
        }
        let b = bn / n;
        let out = dispatch!("mpn-col2im", s, l, |c| col2im_kernel(c, b, g));
        Ok((out, g.image_shape(b)))
    }

    fn bwd(&self, _: &Tensor, _: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1(Im2Col(self.0))?))
    }
}

/// Forward epilogue: `(C_out, B·N)` matmul result → output in `layout`, adding the bias and
/// applying the ReLU on the way.
fn epilogue<T: Float + PartialOrd>(
    y: &[T],
    bias: &[T],
    relu: bool,
    c_out: usize,
    b: usize,
    n: usize,
    layout: ActLayout,
) -> Vec<T> {
    let mut dst = vec![T::default(); c_out * b * n];
    if n == 0 {
        return dst;
    }
    let zero = T::default();
    dst.par_chunks_mut(n).enumerate().for_each(|(k, d)| {
        // Output block k is (image, channel) for NCHW, (channel, image) for CNHW.
        let (co, src) = match layout {
            ActLayout::Nchw => {
                let (bi, co) = (k / c_out, k % c_out);
                (co, &y[(co * b + bi) * n..][..n])
            }
            ActLayout::Cnhw => (k / b, &y[k * n..][..n]),
        };
        let bv = bias[co];
        if relu {
            for (d, v) in d.iter_mut().zip(src) {
                let t = *v + bv;
                *d = if t > zero { t } else { zero };
            }
        } else {
            for (d, v) in d.iter_mut().zip(src) {
                *d = *v + bv;
            }
        }
    });
    dst
}

/// Backward prologue: `dy` (in `layout`) → `dy'` as `(C_out, B·N)`, masked by `res > 0` when
/// the ReLU was fused; also returns the bias gradient (row sums of `dy'`).
#[allow(clippy::too_many_arguments)]
fn prologue<T: Float + PartialOrd>(
    dy: &[T],
    res: &[T],
    relu: bool,
    c_out: usize,
    b: usize,
    n: usize,
    layout: ActLayout,
) -> (Vec<T>, Vec<T>) {
    let mut dst = vec![T::default(); c_out * b * n];
    let zero = T::default();
    if n == 0 || b == 0 {
        return (dst, vec![zero; c_out]);
    }
    let db: Vec<T> = dst
        .par_chunks_mut(b * n)
        .enumerate()
        .map(|(co, row)| {
            let mut acc = zero;
            for (bi, d) in row.chunks_exact_mut(n).enumerate() {
                let off = match layout {
                    ActLayout::Nchw => (bi * c_out + co) * n,
                    ActLayout::Cnhw => (co * b + bi) * n,
                };
                let (g, r) = (&dy[off..][..n], &res[off..][..n]);
                let mut part = zero;
                if relu {
                    for ((d, g), r) in d.iter_mut().zip(g).zip(r) {
                        if *r > zero {
                            *d = *g;
                            part += *g;
                        }
                    }
                } else {
                    for (d, g) in d.iter_mut().zip(g) {
                        *d = *g;
                        part += *g;
                    }
                }
                acc += part;
            }
            acc
        })
        .collect();
    (dst, db)
}

/// The fused convolution `(x, w, bias) → [relu](conv(x, w) + bias)` as one custom op.
struct Conv2dOp {
    g: Im2ColGeometry,
    c_out: usize,
    relu: bool,
    /// `(K, B·N)` column matrix of the forward pass, taken by the backward pass.
    cols: std::sync::Mutex<Option<Tensor>>,
}

impl Conv2dOp {
    fn fwd<T: Float + PartialOrd>(
        &self,
        x: &[T],
        b: usize,
        w: &[T],
        bias: &[T],
    ) -> candle_core::Result<Vec<T>> {
        let g = &self.g;
        let n = g.out_h() * g.out_w();
        let dev = candle_core::Device::Cpu;
        let cols = Tensor::from_vec(im2col_kernel(x, b, g), (g.rows(), b * n), &dev)?;
        let wt = Tensor::from_slice(w, (self.c_out, g.rows()), &dev)?;
        let y = wt.matmul(&cols)?; // (C_out, B·N)
        let out = with_slice::<T, _>(&y, |y| {
            epilogue(y, bias, self.relu, self.c_out, b, n, g.layout)
        })?;
        if let Ok(mut c) = self.cols.lock() {
            *c = Some(cols);
        }
        Ok(out)
    }

    /// `(dy', db)` from the output gradient.
    fn prologue<T: Float + PartialOrd>(
        &self,
        dy: &Tensor,
        res: &Tensor,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let n = self.g.out_h() * self.g.out_w();
        let b = dy.elem_count() / (self.c_out * n).max(1);
        let res = res.detach();
        let (d, db) = with_slice::<T, _>(&dy.detach(), |dy| {
            with_slice::<T, _>(&res, |res| {
                prologue(dy, res, self.relu, self.c_out, b, n, self.g.layout)
            })
        })??;
        let dev = candle_core::Device::Cpu;
        Ok((
            Tensor::from_vec(d, (self.c_out, b * n), &dev)?,
            Tensor::from_vec(db, self.c_out, &dev)?,
        ))
    }
}

impl CustomOp3 for Conv2dOp {
    fn name(&self) -> &'static str {
        "mpn-conv2d"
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
        let g = &self.g;
        let (b, ..) = g.image_dims(l1.shape())?;
        let shape = match g.layout {
            ActLayout::Nchw => Shape::from((b, self.c_out, g.out_h(), g.out_w())),
            ActLayout::Cnhw => Shape::from((self.c_out, b, g.out_h(), g.out_w())),
        };
        let name = "mpn-conv2d";
        let out = match (s1, s2, s3) {
            (CpuStorage::F32(_), CpuStorage::F32(_), CpuStorage::F32(_)) => {
                CpuStorage::F32(self.fwd(
                    contiguous::<f32>(s1, l1, name)?,
                    b,
                    contiguous::<f32>(s2, l2, name)?,
                    contiguous::<f32>(s3, l3, name)?,
                )?)
            }
            (CpuStorage::F64(_), CpuStorage::F64(_), CpuStorage::F64(_)) => {
                CpuStorage::F64(self.fwd(
                    contiguous::<f64>(s1, l1, name)?,
                    b,
                    contiguous::<f64>(s2, l2, name)?,
                    contiguous::<f64>(s3, l3, name)?,
                )?)
            }
            _ => candle_core::bail!(
                "{name}: unsupported dtypes {:?}, {:?}, {:?}",
                s1.dtype(),
                s2.dtype(),
                s3.dtype()
            ),
        };
        Ok((out, shape))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        bias: &Tensor,
        res: &Tensor,
        dy: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = self.g;
        let c_out = self.c_out;
        let (dy2, db) = match dy.dtype() {
            DType::F32 => self.prologue::<f32>(dy, res)?,
            DType::F64 => self.prologue::<f64>(dy, res)?,
            dt => candle_core::bail!("mpn-conv2d: unsupported dtype {dt:?}"),
        };
        let cached = self.cols.lock().ok().and_then(|mut c| c.take());
        let dw = if w.track_op() {
            let cols = match cached {
                Some(c) => c,
                None => x.detach().contiguous()?.apply_op1_no_bwd(&Im2Col(g))?,
            };
            // (K, B·N) @ (B·N, C_out) = dWᵀ, measured faster than dy' @ colsᵀ.
            let dwt = cols.matmul(&dy2.t()?)?;
            Some(dwt.t()?.reshape(w.shape())?)
        } else {
            None
        };
        let dx = if x.track_op() {
            let wm = w.detach().reshape((c_out, g.rows()))?;
            let dcols = wm.t()?.matmul(&dy2)?; // (K, B·N)
            Some(dcols.apply_op1_no_bwd(&Col2Im(g))?)
        } else {
            None
        };
        let db = if bias.track_op() { Some(db) } else { None };
        Ok((dx, dw, db))
    }
}

/// Options of [`conv2d_fused`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvOptions {
    /// Stride on both axes (≥ 1).
    pub stride: usize,
    /// Zero padding on both axes and sides.
    pub padding: usize,
    /// Apply a ReLU to the output (fused: no extra pass, and its backward reuses the output).
    pub relu: bool,
    /// Layout of the input and output activations.
    pub layout: ActLayout,
}

impl Default for ConvOptions {
    fn default() -> Self {
        Self {
            stride: 1,
            padding: 0,
            relu: false,
            layout: ActLayout::Nchw,
        }
    }
}

/// `[relu](conv2d(x, w) + bias)` in one custom op: `x` is `(B, C_in, H, W)` (or
/// `(C_in, B, H, W)` for [`ActLayout::Cnhw`]), `w` `(C_out, C_in, k_h, k_w)`, `bias` `(C_out,)`;
/// the output has the input's layout. Differentiable in `x`, `w` and `bias` (first order).
///
/// On the CPU with f32/f64 this is the im2col + matmul custom op (see the module docs); on other
/// devices or dtypes it falls back to candle's `conv2d` followed by bias and ReLU.
pub fn conv2d_fused(
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    opt: ConvOptions,
) -> candle_core::Result<Tensor> {
    let (d0, d1, h, wd) = x.dims4()?;
    let (c_out, c_in_w, kh, kw) = w.dims4()?;
    let c_in = match opt.layout {
        ActLayout::Nchw => d1,
        ActLayout::Cnhw => d0,
    };
    if c_in != c_in_w {
        candle_core::bail!(
            "conv2d: input {:?} has {c_in} channels but the kernel {:?} expects {c_in_w}",
            x.shape(),
            w.shape()
        )
    }
    if let Some(b) = bias {
        if b.dims() != [c_out] {
            candle_core::bail!("conv2d: bias {:?} should be ({c_out},)", b.shape())
        }
    }
    let g = Im2ColGeometry {
        channels: c_in,
        height: h,
        width: wd,
        kernel_h: kh,
        kernel_w: kw,
        stride: opt.stride,
        padding: opt.padding,
        layout: opt.layout,
    };
    g.check()?;
    if !x.device().is_cpu() || !matches!(x.dtype(), DType::F32 | DType::F64) {
        let xn = match opt.layout {
            ActLayout::Nchw => x.clone(),
            ActLayout::Cnhw => x.transpose(0, 1)?,
        };
        let mut y = xn.conv2d(w, opt.padding, opt.stride, 1, 1)?;
        if let Some(b) = bias {
            y = y.broadcast_add(&b.reshape((1, c_out, 1, 1))?)?;
        }
        if opt.relu {
            y = y.relu()?;
        }
        return match opt.layout {
            ActLayout::Nchw => Ok(y),
            ActLayout::Cnhw => y.transpose(0, 1)?.contiguous(),
        };
    }
    let zeros;
    let bias = match bias {
        Some(b) => b.contiguous()?,
        None => {
            zeros = Tensor::zeros(c_out, x.dtype(), x.device())?;
            zeros
        }
    };
    let op = Conv2dOp {
        g,
        c_out,
        relu: opt.relu,
        cols: std::sync::Mutex::new(None),
    };
    x.contiguous()?.apply_op3(&w.contiguous()?, &bias, op)
}

/// 2-D convolution `x (B, C_in, H, W) ⋆ w (C_out, C_in, k_h, k_w)` → `(B, C_out, H_out, W_out)`
/// with equal stride and zero padding on both axes, dilation 1, one group: the same result
/// as candle's `x.conv2d(w, padding, stride, 1, 1)`, differentiable in `x` and `w` (first
/// order: the gradients are not differentiable again). See [`conv2d_fused`].
pub fn conv2d(
    x: &Tensor,
    w: &Tensor,
    stride: usize,
    padding: usize,
) -> candle_core::Result<Tensor> {
    let opt = ConvOptions {
        stride,
        padding,
        ..ConvOptions::default()
    };
    conv2d_fused(x, w, None, opt)
}

/// [`conv2d`] on channel-major activations: `x (C_in, B, H, W)` → `(C_out, B, H_out, W_out)`,
/// the kernel still `(C_out, C_in, k_h, k_w)`. Saves the two reordering copies of [`conv2d`].
pub fn conv2d_cnhw(
    x: &Tensor,
    w: &Tensor,
    stride: usize,
    padding: usize,
) -> candle_core::Result<Tensor> {
    let opt = ConvOptions {
        stride,
        padding,
        relu: false,
        layout: ActLayout::Cnhw,
    };
    conv2d_fused(x, w, None, opt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn geometry_matches_candle_formula() {
        let g = Im2ColGeometry {
            channels: 2,
            height: 7,
            width: 6,
            kernel_h: 3,
            kernel_w: 3,
            stride: 2,
            padding: 1,
            layout: ActLayout::Nchw,
        };
        assert_eq!((g.out_h(), g.out_w()), (4, 3));
        assert_eq!(g.rows(), 18);
    }

    #[test]
    fn im2col_small_by_hand() -> candle_core::Result<()> {
        // 1×1×3×3 input 1..9, 2×2 kernel, stride 1, no padding → 4 rows × 4 columns.
        let x = Tensor::arange(1f32, 10., &Device::Cpu)?.reshape((1, 1, 3, 3))?;
        let g = Im2ColGeometry {
            channels: 1,
            height: 3,
            width: 3,
            kernel_h: 2,
            kernel_w: 2,
            stride: 1,
            padding: 0,
            layout: ActLayout::Nchw,
        };
        let cols = x.apply_op1(Im2Col(g))?.to_vec2::<f32>()?;
        assert_eq!(
            cols,
            vec![
                vec![1., 2., 4., 5.],
                vec![2., 3., 5., 6.],
                vec![4., 5., 7., 8.],
                vec![5., 6., 8., 9.],
            ]
        );
        Ok(())
    }

    #[test]
    fn col2im_is_the_adjoint_of_im2col() -> candle_core::Result<()> {
        // <im2col(x), c> == <x, col2im(c)> for random x, c, in both layouts.
        let dev = Device::Cpu;
        for layout in [ActLayout::Nchw, ActLayout::Cnhw] {
            let g = Im2ColGeometry {
                channels: 3,
                height: 5,
                width: 7,
                kernel_h: 3,
                kernel_w: 2,
                stride: 2,
                padding: 1,
                layout,
            };
            let x = Tensor::randn(0f64, 1., g.image_shape(2), &dev)?;
            let c = Tensor::randn(0f64, 1., (g.rows(), 2 * g.out_h() * g.out_w()), &dev)?;
            let lhs = (x.apply_op1(Im2Col(g))? * &c)?.sum_all()?.to_scalar::<f64>()?;
            let rhs = (x * c.apply_op1(Col2Im(g))?)?.sum_all()?.to_scalar::<f64>()?;
            assert!((lhs - rhs).abs() < 1e-9 * lhs.abs().max(1.0), "{lhs} vs {rhs}");
        }
        Ok(())
    }

    #[test]
    fn cnhw_equals_nchw() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 1., (3, 4, 9, 8), &dev)?;
        let w = Tensor::randn(0f32, 1., (5, 4, 3, 3), &dev)?;
        let a = conv2d(&x, &w, 2, 1)?;
        let b = conv2d_cnhw(&x.transpose(0, 1)?.contiguous()?, &w, 2, 1)?.transpose(0, 1)?;
        let d = (a - b)?.abs()?.max_all()?.to_scalar::<f32>()?;
        assert!(d < 1e-5, "max diff {d}");
        Ok(())
    }
}
