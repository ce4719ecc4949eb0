//! Fast 2-D convolution for candle's CPU backend: im2col + matmul, as candle custom ops.
//!
//! candle 0.11's CPU `conv2d` — and even more its backward pass, which goes through
//! `conv_transpose2d` and a transposed `conv2d` — runs far below the speed of its matmul.
//! [`conv2d_sum`] computes `[relu](Σ_i conv2d(x_i, w_i) + bias)` for one or two inputs that
//! land on the same output grid as a single candle custom op ([`CustomOp2`] / [`CustomOp3`])
//! on the inputs and one stacked weight `W = [W_1 | W_2 | bias]` `(C_out, K + 1)`
//! (`K = Σ C_in,i·k_h,i·k_w,i`; the bias multiplies a row of ones):
//!
//! ```text
//! forward, per chunk of images b ∈ [b0, b0 + bc), chunks in parallel (rayon):
//!   cols = [im2col(x_1[chunk]); im2col(x_2[chunk]); 1ᵀ]    (K + 1, bc·N),  N = H_out·W_out
//!   y    = W @ cols                                        (C_out, bc·N)   candle matmul (gemm)
//!   out[chunk] = [relu](y) reordered to (bc, C_out, H_out, W_out)
//! backward, per chunk:
//!   dy'  = [out > 0 ⊙] dy[chunk] as (C_out, bc·N)
//!   dWᵀ += cols @ dy'ᵀ                                     (K + 1, C_out)  (cols recomputed)
//!   dx_i[chunk] = col2im(W_iᵀ @ dy')
//! ```
//!
//! Chunks hold about [`CHUNK_BYTES`] of columns, so the column matrix stays in the core's L2
//! cache, and there are at least two per thread. The columns are recomputed in the backward
//! pass instead of being stored, so the op keeps no large buffers alive; none of the
//! intermediates enters candle's autograd graph (whose accumulation would add passes over
//! them). The gradients themselves are not differentiable again (first order only).
//!
//! [`conv2d_fused`] (one input, bias, optional ReLU) and [`conv2d`] (candle's signature) are
//! the one-input cases. [`residual_block`] runs a whole residual block — conv1 + ReLU, then
//! conv2 + 1×1 shortcut + biases + ReLU as one stacked matmul — per chunk in one op, keeping
//! `h` for its backward pass. [`Im2Col`] and [`Col2Im`] are also exposed as differentiable custom
//! ops on the whole batch (each the other's backward pass). Only the CPU device with f32 or
//! f64 runs the custom ops; other devices and dtypes fall back to candle's `conv2d`.

use candle_core::backend::BackendStorage;
use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, CustomOp3, DType, Layout, Shape, Tensor, WithDType,
};
use rayon::prelude::*;

/// Target size in bytes of one chunk's column matrix (the per-core L2 cache is 2 MiB here;
/// larger chunks also mean fewer matmul calls, each of which has a fixed cost in candle).
pub const CHUNK_BYTES: usize = 2 * 1024 * 1024;

/// Geometry of an im2col / col2im transform on `(B, C, H, W)` images (dilation 1, one group).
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

    /// Floating-point operations (2 per multiply–add) of a convolution with `c_out` filters
    /// over `batch` images, forward only.
    pub fn flops(&self, batch: usize, c_out: usize) -> f64 {
        2.0 * (batch * c_out * self.rows() * self.out_h() * self.out_w()) as f64
    }

    fn check(&self) -> candle_core::Result<()> {
        if self.stride == 0 || self.kernel_h == 0 || self.kernel_w == 0 {
            candle_core::bail!("im2col: stride and kernel must be positive, got {self:?}")
        }
        if self.channels == 0 || self.height == 0 || self.width == 0 {
            candle_core::bail!("im2col: empty image, {self:?}")
        }
        if self.height + 2 * self.padding < self.kernel_h
            || self.width + 2 * self.padding < self.kernel_w
        {
            candle_core::bail!("im2col: kernel larger than the padded input, {self:?}")
        }
        Ok(())
    }

    /// Batch size of an image tensor of this geometry.
    fn batch(&self, shape: &Shape) -> candle_core::Result<usize> {
        let (b, c, h, w) = shape.dims4()?;
        if (c, h, w) != (self.channels, self.height, self.width) {
            candle_core::bail!("im2col: image {shape:?} does not match {self:?}")
        }
        Ok(b)
    }
}

/// Element types the custom ops support.
trait Float: WithDType + Copy + Send + Sync + std::ops::AddAssign + Default + PartialOrd {}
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

/// Runs `f` on the contiguous CPU data of `t`.
fn with_slice<T: Float, R>(t: &Tensor, f: impl FnOnce(&[T]) -> R) -> candle_core::Result<R> {
    let t = t.contiguous()?;
    let (st, l) = t.storage_and_layout();
    match &*st {
        candle_core::Storage::Cpu(cs) => Ok(f(contiguous::<T>(cs, l, "mpn-conv")?)),
        _ => candle_core::bail!("mpn-conv: CPU tensors only"),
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

/// Writes row `r` of image `plane`'s patches (`N` values) into `dst` (pre-zeroed).
fn im2col_row<T: Float>(plane: &[T], g: &Im2ColGeometry, r: usize, dst: &mut [T]) {
    let (h, w, kh, kw, s, p) = (
        g.height, g.width, g.kernel_h, g.kernel_w, g.stride, g.padding,
    );
    let ow_n = g.out_w();
    let i = (r / kw) % kh;
    let j = r % kw;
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
}

/// Adds row `r` of the column matrix (`N` values in `src`) into its image `plane`.
fn col2im_row<T: Float>(src: &[T], g: &Im2ColGeometry, r: usize, plane: &mut [T]) {
    let (h, w, kh, kw, s, p) = (
        g.height, g.width, g.kernel_h, g.kernel_w, g.stride, g.padding,
    );
    let ow_n = g.out_w();
    let i = (r / kw) % kh;
    let j = r % kw;
    let (lo, hi) = valid_cols(w, ow_n, j, s, p);
    if lo == hi {
        return;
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

/// im2col of the `bc` images in `x` (`(bc, C, H, W)`, contiguous) into a `(K, bc·N)` matrix;
/// parallel over row blocks when `par`.
fn im2col<T: Float>(x: &[T], bc: usize, g: &Im2ColGeometry, par: bool) -> Vec<T> {
    let (hw, n) = (g.height * g.width, g.out_h() * g.out_w());
    let mut cols = vec![T::default(); bc * g.rows() * n];
    if n == 0 || hw == 0 {
        return cols;
    }
    let k2 = g.kernel_h * g.kernel_w;
    let f = |(rb, dst): (usize, &mut [T])| {
        let (r, bi) = (rb / bc, rb % bc);
        let plane = &x[(bi * g.channels + r / k2) * hw..][..hw];
        im2col_row(plane, g, r, dst);
    };
    if par {
        cols.par_chunks_mut(n).enumerate().for_each(f);
    } else {
        cols.chunks_mut(n).enumerate().for_each(f);
    }
    cols
}

/// Sequential im2col of the `bc` images in `x` (`(bc, C, H, W)`) into `cols` (`K` rows of
/// `bc·N` values, pre-zeroed: padding positions are left untouched).
fn im2col_into<T: Float>(cols: &mut [T], x: &[T], bc: usize, g: &Im2ColGeometry) {
    let (h, w, kh, kw, s, p) = (
        g.height, g.width, g.kernel_h, g.kernel_w, g.stride, g.padding,
    );
    let (hw, oh_n, ow_n) = (h * w, g.out_h(), g.out_w());
    let n = oh_n * ow_n;
    let k2 = kh * kw;
    for (r, rows) in cols.chunks_exact_mut(bc * n).enumerate().take(g.rows()) {
        let (c, i, j) = (r / k2, (r / kw) % kh, r % kw);
        let (lo, hi) = valid_cols(w, ow_n, j, s, p);
        if lo == hi {
            continue;
        }
        let len = hi - lo;
        let iw0 = lo * s + j - p;
        // Output rows oh with 0 <= oh·s + i − p < h.
        let oh_lo = p.saturating_sub(i).div_ceil(s).min(oh_n);
        let oh_hi = if h + p > i {
            ((h + p - i - 1) / s + 1).min(oh_n)
        } else {
            0
        };
        for (bi, dst) in rows.chunks_exact_mut(n).enumerate() {
            let plane = &x[(bi * g.channels + c) * hw..][..hw];
            for oh in oh_lo..oh_hi.max(oh_lo) {
                let src = &plane[(oh * s + i - p) * w + iw0..];
                let drow = &mut dst[oh * ow_n + lo..][..len];
                if s == 1 {
                    drow.copy_from_slice(&src[..len]);
                } else {
                    let src = &src[..(len - 1) * s + 1];
                    for (t, d) in drow.iter_mut().enumerate() {
                        *d = src[t * s];
                    }
                }
            }
        }
    }
}

/// col2im of a `(K, bc·N)` matrix into `dx` (`(bc, C, H, W)`, pre-zeroed); parallel over
/// image planes when `par`.
fn col2im<T: Float>(cols: &[T], bc: usize, g: &Im2ColGeometry, dx: &mut [T], par: bool) {
    let (hw, n) = (g.height * g.width, g.out_h() * g.out_w());
    if n == 0 || hw == 0 {
        return;
    }
    let k2 = g.kernel_h * g.kernel_w;
    let f = |(pi, plane): (usize, &mut [T])| {
        let (bi, c) = (pi / g.channels, pi % g.channels);
        for r in c * k2..(c + 1) * k2 {
            col2im_row(&cols[(r * bc + bi) * n..][..n], g, r, plane);
        }
    };
    if par {
        dx.par_chunks_mut(hw).enumerate().for_each(f);
    } else {
        dx.chunks_mut(hw).enumerate().for_each(f);
    }
}

/// Dispatches a generic kernel over the f32/f64 CPU storage of one operand.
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

/// `im2col` as a differentiable candle op: `(B, C, H, W)` images → the
/// `(C·k_h·k_w, B·H_out·W_out)` column matrix. Its backward pass is [`Col2Im`].
/// CPU only, f32/f64.
#[derive(Debug, Clone, Copy)]
pub struct Im2Col(pub Im2ColGeometry);

/// `col2im`, the adjoint of [`Im2Col`]: `(C·k_h·k_w, B·H_out·W_out)` → `(B, C, H, W)`,
/// summing overlapping patches. Its backward pass is [`Im2Col`]. CPU only, f32/f64.
#[derive(Debug, Clone, Copy)]
pub struct Col2Im(pub Im2ColGeometry);

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "mpn-im2col"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = &self.0;
        g.check()?;
        let b = g.batch(l.shape())?;
        let shape = Shape::from((g.rows(), b * g.out_h() * g.out_w()));
        let out = dispatch!("mpn-im2col", s, l, |x| im2col(x, b, g, true));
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
        let out = dispatch!("mpn-col2im", s, l, |c| {
            let mut dx = vec![Default::default(); b * g.channels * g.height * g.width];
            col2im(c, b, g, &mut dx, true);
            dx
        });
        Ok((out, Shape::from((b, g.channels, g.height, g.width))))
    }

    fn bwd(&self, _: &Tensor, _: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1(Im2Col(self.0))?))
    }
}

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

/// Borrows the contiguous CPU slices of several tensors at once.
fn slices_of<'a, T: Float>(
    guards: &'a [(candle_core::StorageRef<'a>, &'a Layout)],
) -> candle_core::Result<Vec<&'a [T]>> {
    guards
        .iter()
        .map(|(st, l)| match &**st {
            candle_core::Storage::Cpu(cs) => contiguous::<T>(cs, l, "mpn-conv2d"),
            _ => candle_core::bail!("mpn-conv2d: CPU tensors only"),
        })
        .collect()
}

impl SumConvOp {
    /// Rows of the stacked column matrix, `K_1 + … + K_t + 1` (the last one is all ones).
    fn k_total(&self) -> usize {
        self.geoms.iter().map(Im2ColGeometry::rows).sum::<usize>() + 1
    }

    /// Output pixels per image, `N`.
    fn n(&self) -> usize {
        self.geoms[0].out_h() * self.geoms[0].out_w()
    }

    /// Images per chunk: about [`CHUNK_BYTES`] of columns, at least two chunks per thread.
    fn chunk(&self, b: usize, elem: usize) -> usize {
        let per_image = (self.k_total() * self.n() * elem).max(1);
        let by_cache = (CHUNK_BYTES / per_image).max(1);
        let by_threads = b.div_ceil(2 * rayon::current_num_threads()).max(1);
        by_cache.min(by_threads)
    }

    /// The stacked column matrix `(K_total, bc·N)` of images `b0 .. b0 + bc` of every input.
    fn cols<T: Float>(&self, xs: &[&[T]], b0: usize, bc: usize) -> Vec<T> {
        let bn = bc * self.n();
        let mut cols = vec![T::default(); self.k_total() * bn];
        let mut rest = &mut cols[..];
        for (x, g) in xs.iter().zip(&self.geoms) {
            let img = g.channels * g.height * g.width;
            let (part, tail) = rest.split_at_mut(g.rows() * bn);
            im2col_into(part, &x[b0 * img..(b0 + bc) * img], bc, g);
            rest = tail;
        }
        rest.fill(T::one());
        cols
    }

    fn fwd<T: Float>(&self, xs: &[&[T]], b: usize, w: &[T]) -> candle_core::Result<Vec<T>> {
        let (c_out, n, kt) = (self.c_out, self.n(), self.k_total());
        let mut out = vec![T::default(); b * c_out * n];
        if out.is_empty() {
            return Ok(out);
        }
        let chunk = self.chunk(b, std::mem::size_of::<T>());
        let dev = candle_core::Device::Cpu;
        let wt = Tensor::from_slice(w, (c_out, kt), &dev)?;
        let zero = T::default();
        out.par_chunks_mut(chunk * c_out * n)
            .enumerate()
            .try_for_each(|(ci, out_c)| -> candle_core::Result<()> {
                let (b0, bc) = (ci * chunk, out_c.len() / (c_out * n));
                let cols = Tensor::from_vec(self.cols(xs, b0, bc), (kt, bc * n), &dev)?;
                let y = wt.matmul(&cols)?; // (C_out, bc·N)
                with_slice::<T, _>(&y, |y| {
                    // out_c is (bc, C_out, N); y is (C_out, bc, N).
                    for (blk, d) in out_c.chunks_exact_mut(n).enumerate() {
                        let (bi, co) = (blk / c_out, blk % c_out);
                        let src = &y[(co * bc + bi) * n..][..n];
                        if self.relu {
                            for (d, v) in d.iter_mut().zip(src) {
                                *d = if *v > zero { *v } else { zero };
                            }
                        } else {
                            d.copy_from_slice(src);
                        }
                    }
                })
            })?;
        Ok(out)
    }

    /// Input gradients (empty where not wanted) and `dWᵀ` `(K_total, C_out)` (if `want_w`).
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
        let chunk = self.chunk(b, std::mem::size_of::<T>());
        let n_chunks = b.div_ceil(chunk);
        let dev = candle_core::Device::Cpu;
        let zero = T::default();
        // Wᵀ split by input: rows row0 .. row0 + K_i of the (K_total, C_out) matrix.
        let wt = w.detach().t()?.contiguous()?;
        let mut wt_parts = Vec::with_capacity(self.geoms.len());
        let mut row0 = 0;
        for g in &self.geoms {
            wt_parts.push(wt.narrow(0, row0, g.rows())?.contiguous()?);
            row0 += g.rows();
        }
        let wt_inputs = wt.narrow(0, 0, row0)?.contiguous()?;
        let mut dxs: Vec<Vec<T>> = self
            .geoms
            .iter()
            .zip(want_x)
            .map(|(g, &want)| {
                let len = if want {
                    b * g.channels * g.height * g.width
                } else {
                    0
                };
                vec![zero; len]
            })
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
                let size = chunk * g.channels * g.height * g.width;
                for (pc, part) in per_chunk.iter_mut().zip(dx.chunks_mut(size)) {
                    pc.push(Some(part));
                }
            }
        }
        let parts = per_chunk
            .par_iter_mut()
            .enumerate()
            .map(|(ci, dx_c)| -> candle_core::Result<Option<Tensor>> {
                let (b0, bc) = (ci * chunk, chunk.min(b - ci * chunk));
                // dy' = [masked] dy of the chunk as (C_out, bc·N).
                let mut d: Vec<T> = Vec::with_capacity(c_out * bc * n);
                for co in 0..c_out {
                    for bi in 0..bc {
                        let off = ((b0 + bi) * c_out + co) * n;
                        let gy = &dy[off..][..n];
                        if self.relu {
                            let r = &res[off..][..n];
                            d.extend(
                                gy.iter()
                                    .zip(r)
                                    .map(|(g, r)| if *r > zero { *g } else { zero }),
                            );
                        } else {
                            d.extend_from_slice(gy);
                        }
                    }
                }
                let d = Tensor::from_vec(d, (c_out, bc * n), &dev)?;
                let dwt = if want_w {
                    let cols = Tensor::from_vec(self.cols(xs, b0, bc), (kt, bc * n), &dev)?;
                    Some(cols.matmul(&d.t()?)?) // (K_total, C_out)
                } else {
                    None
                };
                if dx_c.iter().all(Option::is_some) {
                    // Every input wants its gradient: one matmul for all of them.
                    let dcols = wt_inputs.matmul(&d)?; // (K_1 + K_2, bc·N)
                    with_slice::<T, _>(&dcols, |dc| {
                        let mut row0 = 0;
                        for (g, dx) in self.geoms.iter().zip(dx_c.iter_mut()) {
                            let rows = &dc[row0 * bc * n..(row0 + g.rows()) * bc * n];
                            if let Some(dx) = dx {
                                col2im(rows, bc, g, dx, false);
                            }
                            row0 += g.rows();
                        }
                    })?;
                } else {
                    for ((g, wt_i), dx) in self.geoms.iter().zip(&wt_parts).zip(dx_c.iter_mut()) {
                        if let Some(dx) = dx {
                            let dcols = wt_i.matmul(&d)?; // (K_i, bc·N)
                            with_slice::<T, _>(&dcols, |dc| col2im(dc, bc, g, dx, false))?;
                        }
                    }
                }
                Ok(dwt)
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        drop(per_chunk);
        let mut dwt: Option<Tensor> = None;
        for p in parts.into_iter().flatten() {
            dwt = Some(match dwt {
                None => p,
                Some(acc) => (acc + p)?,
            });
        }
        Ok((dxs, dwt))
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
        macro_rules! run {
            ($t:ty, $variant:ident) => {{
                let xs = ins
                    .iter()
                    .map(|(s, l)| contiguous::<$t>(s, l, name))
                    .collect::<candle_core::Result<Vec<_>>>()?;
                CpuStorage::$variant(self.fwd(&xs, b, contiguous::<$t>(w.0, w.1, name)?)?)
            }};
        }
        let out = match w.0 {
            CpuStorage::F32(_) => run!(f32, F32),
            CpuStorage::F64(_) => run!(f64, F64),
            s => candle_core::bail!("{name}: unsupported dtype {:?}", s.dtype()),
        };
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
        macro_rules! run {
            ($t:ty) => {{
                let (dxs, dwt) = self.bwd_cpu::<$t>(xs, w, res, dy, &want_x, want_w)?;
                let dxs = dxs
                    .into_iter()
                    .zip(xs)
                    .zip(&want_x)
                    .map(|((v, x), &want)| {
                        want.then(|| Tensor::from_vec(v, x.shape(), &dev))
                            .transpose()
                    })
                    .collect::<candle_core::Result<Vec<_>>>()?;
                let dw = dwt.map(|t| t.t()?.contiguous()).transpose()?;
                Ok((dxs, dw))
            }};
        }
        match dy.dtype() {
            DType::F32 => run!(f32),
            DType::F64 => run!(f64),
            dt => candle_core::bail!("mpn-conv2d: unsupported dtype {dt:?}"),
        }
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
/// (what [`residual_block`] fuses further).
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
    if !dev.is_cpu() || !matches!(dtype, DType::F32 | DType::F64) {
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
        _ => unreachable!("checked above"),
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

/// `(C, bc·N)` matmul result → `(bc, C, N)` images with a ReLU, into `dst`.
fn relu_to_images<T: Float>(y: &[T], c: usize, bc: usize, n: usize, dst: &mut [T]) {
    let zero = T::default();
    for (blk, d) in dst.chunks_exact_mut(n).enumerate() {
        let (bi, co) = (blk / c, blk % c);
        let src = &y[(co * bc + bi) * n..][..n];
        for (d, v) in d.iter_mut().zip(src) {
            *d = if *v > zero { *v } else { zero };
        }
    }
}

/// `(bc, C, N)` gradient images masked by `m > 0` → the `(C, bc·N)` matrix.
fn masked_matrix<T: Float>(g: &[T], m: &[T], c: usize, bc: usize, n: usize) -> Vec<T> {
    let zero = T::default();
    let mut d = Vec::with_capacity(c * bc * n);
    for co in 0..c {
        for bi in 0..bc {
            let off = (bi * c + co) * n;
            let (g, m) = (&g[off..off + n], &m[off..off + n]);
            d.extend(
                g.iter()
                    .zip(m)
                    .map(|(g, m)| if *m > zero { *g } else { zero }),
            );
        }
    }
    d
}

/// Sums per-chunk `(K, C)` gradient parts and returns the transposed `(C, K)` sum.
fn sum_transposed(parts: impl Iterator<Item = Tensor>) -> candle_core::Result<Option<Tensor>> {
    let mut acc: Option<Tensor> = None;
    for p in parts {
        acc = Some(match acc {
            None => p,
            Some(a) => (a + p)?,
        });
    }
    acc.map(|a| a.t()?.contiguous()).transpose()
}

impl BlockOp {
    fn n(&self) -> usize {
        self.g1.out_h() * self.g1.out_w()
    }

    /// Rows of conv1's stacked columns `[im2col(x); 1]`.
    fn k1(&self) -> usize {
        self.g1.rows() + 1
    }

    /// Rows of the second matmul's stacked columns `[im2col(h); im2col₁ₓ₁(x); 1]`.
    fn k2(&self) -> usize {
        self.g2.rows() + self.gs.rows() + 1
    }

    fn chunk(&self, b: usize, elem: usize) -> usize {
        let per_image = (self.k1().max(self.k2()) * self.n() * elem).max(1);
        let by_cache = (CHUNK_BYTES / per_image).max(1);
        by_cache.min(b.div_ceil(2 * rayon::current_num_threads()).max(1))
    }

    fn cols1<T: Float>(&self, x: &[T], bc: usize) -> Vec<T> {
        let bn = bc * self.n();
        let mut cols = vec![T::default(); self.k1() * bn];
        let (a, ones) = cols.split_at_mut(self.g1.rows() * bn);
        im2col_into(a, x, bc, &self.g1);
        ones.fill(T::one());
        cols
    }

    fn cols2<T: Float>(&self, h: &[T], x: &[T], bc: usize) -> Vec<T> {
        let bn = bc * self.n();
        let mut cols = vec![T::default(); self.k2() * bn];
        let (a, rest) = cols.split_at_mut(self.g2.rows() * bn);
        im2col_into(a, h, bc, &self.g2);
        let (s, ones) = rest.split_at_mut(self.gs.rows() * bn);
        im2col_into(s, x, bc, &self.gs);
        ones.fill(T::one());
        cols
    }

    fn fwd<T: Float>(&self, x: &[T], b: usize, w: &[T]) -> candle_core::Result<Vec<T>> {
        let (c, n, k1, k2) = (self.c, self.n(), self.k1(), self.k2());
        let img = self.g1.channels * self.g1.height * self.g1.width;
        let zero = T::default();
        let mut out = vec![zero; b * c * n];
        let mut h = vec![zero; b * c * n];
        let dev = candle_core::Device::Cpu;
        if !out.is_empty() {
            let chunk = self.chunk(b, std::mem::size_of::<T>());
            let w1 = Tensor::from_slice(&w[..c * k1], (c, k1), &dev)?;
            let w2 = Tensor::from_slice(&w[c * k1..], (c, k2), &dev)?;
            out.par_chunks_mut(chunk * c * n)
                .zip(h.par_chunks_mut(chunk * c * n))
                .enumerate()
                .try_for_each(|(ci, (out_c, h_c))| -> candle_core::Result<()> {
                    let (b0, bc) = (ci * chunk, out_c.len() / (c * n));
                    let x_c = &x[b0 * img..(b0 + bc) * img];
                    let cols1 = Tensor::from_vec(self.cols1(x_c, bc), (k1, bc * n), &dev)?;
                    let hp = w1.matmul(&cols1)?; // (C, bc·N)
                    with_slice::<T, _>(&hp, |hp| relu_to_images(hp, c, bc, n, h_c))?;
                    let cols2 = Tensor::from_vec(self.cols2(h_c, x_c, bc), (k2, bc * n), &dev)?;
                    let y = w2.matmul(&cols2)?; // (C, bc·N)
                    with_slice::<T, _>(&y, |y| relu_to_images(y, c, bc, n, out_c))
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
        let img = self.g1.channels * self.g1.height * self.g1.width;
        let b = x.dim(0)?;
        let chunk = self.chunk(b, std::mem::size_of::<T>());
        let n_chunks = b.div_ceil(chunk);
        let dev = candle_core::Device::Cpu;
        let w = w.detach();
        let w1 = w.narrow(0, 0, c * k1)?.reshape((c, k1))?;
        let w2 = w.narrow(0, c * k1, c * k2)?.reshape((c, k2))?;
        // Transposed weights without the bias column, for the input gradients.
        let w1t = w1.narrow(1, 0, r1)?.t()?.contiguous()?; // (K1, C)
        let w2t = w2.narrow(1, 0, r2 + rs)?.t()?.contiguous()?; // (K2 + Ks, C)
        let mut dx = vec![T::default(); if want_x { b * img } else { 0 }];
        let mut dx_chunks: Vec<Option<&mut [T]>> = if want_x {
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
        let parts = dx_chunks
            .par_iter_mut()
            .enumerate()
            .map(
                |(ci, dx_c)| -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
                    let (b0, bc) = (ci * chunk, chunk.min(b - ci * chunk));
                    let x_c = &x[b0 * img..(b0 + bc) * img];
                    let h_c = &h[b0 * per..(b0 + bc) * per];
                    let (res_c, dy_c) = (
                        &res[b0 * per..(b0 + bc) * per],
                        &dy[b0 * per..(b0 + bc) * per],
                    );
                    // Second matmul: y = relu(W2 @ [cols(h); cols(x); 1]).
                    let d2 = masked_matrix(dy_c, res_c, c, bc, n);
                    let d2 = Tensor::from_vec(d2, (c, bc * n), &dev)?;
                    let dw2t = if want_w {
                        let cols2 = Tensor::from_vec(self.cols2(h_c, x_c, bc), (k2, bc * n), &dev)?;
                        Some(cols2.matmul(&d2.t()?)?) // (K2, C)
                    } else {
                        None
                    };
                    let dcols2 = w2t.matmul(&d2)?; // (K2 + Ks, bc·N)
                    let mut dh = vec![T::default(); bc * per];
                    with_slice::<T, _>(&dcols2, |dc| {
                        col2im(&dc[..r2 * bc * n], bc, &self.g2, &mut dh, false);
                        if let Some(dx_c) = dx_c.as_deref_mut() {
                            col2im(&dc[r2 * bc * n..], bc, &self.gs, dx_c, false);
                        }
                    })?;
                    // First matmul: h = relu(W1 @ [cols(x); 1]).
                    let d1 =
                        Tensor::from_vec(masked_matrix(&dh, h_c, c, bc, n), (c, bc * n), &dev)?;
                    let dw1t = if want_w {
                        let cols1 = Tensor::from_vec(self.cols1(x_c, bc), (k1, bc * n), &dev)?;
                        Some(cols1.matmul(&d1.t()?)?) // (K1, C)
                    } else {
                        None
                    };
                    if let Some(dx_c) = dx_c.as_deref_mut() {
                        let dcols1 = w1t.matmul(&d1)?; // (K1 − 1, bc·N)
                        with_slice::<T, _>(&dcols1, |dc| col2im(dc, bc, &self.g1, dx_c, false))?;
                    }
                    Ok((dw1t, dw2t))
                },
            )
            .collect::<candle_core::Result<Vec<_>>>()?;
        drop(dx_chunks);
        let dw = if want_w {
            let (p1, p2): (Vec<_>, Vec<_>) = parts.into_iter().unzip();
            let d1 = sum_transposed(p1.into_iter().flatten())?;
            let d2 = sum_transposed(p2.into_iter().flatten())?;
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
        let name = "mpn-residual-block";
        let out = match (s1, s2) {
            (CpuStorage::F32(_), CpuStorage::F32(_)) => CpuStorage::F32(self.fwd(
                contiguous::<f32>(s1, l1, name)?,
                b,
                contiguous::<f32>(s2, l2, name)?,
            )?),
            (CpuStorage::F64(_), CpuStorage::F64(_)) => CpuStorage::F64(self.fwd(
                contiguous::<f64>(s1, l1, name)?,
                b,
                contiguous::<f64>(s2, l2, name)?,
            )?),
            _ => candle_core::bail!("{name}: unsupported dtypes"),
        };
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
        macro_rules! run {
            ($t:ty) => {{
                let (dx, dw) = self.bwd_cpu::<$t>(x, &h, w, res, dy, want_x, want_w)?;
                let dx = if want_x {
                    Some(Tensor::from_vec(dx, x.shape(), &dev)?)
                } else {
                    None
                };
                Ok((dx, dw))
            }};
        }
        match dy.dtype() {
            DType::F32 => run!(f32),
            DType::F64 => run!(f64),
            dt => candle_core::bail!("mpn-residual-block: unsupported dtype {dt:?}"),
        }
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
    if !x.device().is_cpu() || !matches!(x.dtype(), DType::F32 | DType::F64) {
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

/// Concatenation of two `(B, C_i, H, W)` tensors along the channel axis, as a custom op whose
/// backward pass returns a gradient only for the inputs that track one (candle's `cat`
/// accumulates a zero-filled gradient for every input, e.g. for a constant image).
#[derive(Debug, Clone, Copy)]
struct CatChannels;

impl CustomOp2 for CatChannels {
    fn name(&self) -> &'static str {
        "mpn-cat-channels"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, c1, h, w) = l1.shape().dims4()?;
        let (b2, c2, h2, w2) = l2.shape().dims4()?;
        if (b, h, w) != (b2, h2, w2) {
            candle_core::bail!("cat_channels: {:?} and {:?} differ", l1.shape(), l2.shape())
        }
        let (p1, p2) = (c1 * h * w, c2 * h * w);
        fn cat<T: Float>(a: &[T], b: &[T], p1: usize, p2: usize) -> Vec<T> {
            let mut out = Vec::with_capacity(a.len() + b.len());
            for (x, y) in a.chunks_exact(p1.max(1)).zip(b.chunks_exact(p2.max(1))) {
                out.extend_from_slice(x);
                out.extend_from_slice(y);
            }
            out
        }
        let name = "mpn-cat-channels";
        let out = match (s1, s2) {
            (CpuStorage::F32(_), CpuStorage::F32(_)) => CpuStorage::F32(cat(
                contiguous::<f32>(s1, l1, name)?,
                contiguous::<f32>(s2, l2, name)?,
                p1,
                p2,
            )),
            (CpuStorage::F64(_), CpuStorage::F64(_)) => CpuStorage::F64(cat(
                contiguous::<f64>(s1, l1, name)?,
                contiguous::<f64>(s2, l2, name)?,
                p1,
                p2,
            )),
            _ => candle_core::bail!("{name}: unsupported dtypes"),
        };
        Ok((out, Shape::from((b, c1 + c2, h, w))))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let c1 = a.dim(1)?;
        let ga = if a.track_op() {
            Some(grad.narrow(1, 0, c1)?.contiguous()?)
        } else {
            None
        };
        let gb = if b.track_op() {
            Some(grad.narrow(1, c1, b.dim(1)?)?.contiguous()?)
        } else {
            None
        };
        Ok((ga, gb))
    }
}

/// `cat([a, b], 1)` for `(B, C_i, H, W)` tensors, computing gradients only for inputs that need
/// them (on the CPU with f32/f64; `Tensor::cat` elsewhere).
pub fn cat_channels(a: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    if !a.device().is_cpu()
        || !matches!(a.dtype(), DType::F32 | DType::F64)
        || a.dtype() != b.dtype()
    {
        return Tensor::cat(&[a, b], 1);
    }
    a.contiguous()?.apply_op2(&b.contiguous()?, CatChannels)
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
        };
        assert_eq!((g.out_h(), g.out_w()), (4, 3));
        assert_eq!(g.rows(), 18);
        assert_eq!(g.flops(2, 5), 2.0 * (2 * 5 * 18 * 12) as f64);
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
        // <im2col(x), c> == <x, col2im(c)> for random x, c.
        let dev = Device::Cpu;
        let g = Im2ColGeometry {
            channels: 3,
            height: 5,
            width: 7,
            kernel_h: 3,
            kernel_w: 2,
            stride: 2,
            padding: 1,
        };
        let x = Tensor::randn(0f64, 1., (2, 3, 5, 7), &dev)?;
        let c = Tensor::randn(0f64, 1., (g.rows(), 2 * g.out_h() * g.out_w()), &dev)?;
        let lhs = (x.apply_op1(Im2Col(g))? * &c)?
            .sum_all()?
            .to_scalar::<f64>()?;
        let rhs = (x * c.apply_op1(Col2Im(g))?)?
            .sum_all()?
            .to_scalar::<f64>()?;
        assert!(
            (lhs - rhs).abs() < 1e-9 * lhs.abs().max(1.0),
            "{lhs} vs {rhs}"
        );
        Ok(())
    }

    #[test]
    fn chunks_cover_the_batch() {
        let g = Im2ColGeometry {
            channels: 16,
            height: 32,
            width: 32,
            kernel_h: 3,
            kernel_w: 3,
            stride: 1,
            padding: 1,
        };
        let op = SumConvOp {
            geoms: vec![g],
            c_out: 16,
            relu: false,
        };
        for b in [1, 2, 3, 7, 32, 33] {
            let c = op.chunk(b, 4);
            assert!(c >= 1 && c <= b, "b={b} chunk={c}");
        }
    }
}
