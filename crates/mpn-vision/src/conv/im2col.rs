//! The im2col geometry, the column kernels (im2col, col2im, the stacked column matrix of
//! the fused ops) and [`Im2Col`] / [`Col2Im`] as differentiable candle ops.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor, WithDType};
use rayon::prelude::*;

use super::pairs::Pairs;
use super::stretch::Stretches;
use super::{contiguous, Float};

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

    /// Output pixels per image, `N = H_out·W_out`.
    pub(super) fn pixels(&self) -> usize {
        self.out_h() * self.out_w()
    }

    /// Elements of one input image, `C·H·W`.
    pub(super) fn image_len(&self) -> usize {
        self.channels * self.height * self.width
    }

    pub(super) fn check(&self) -> candle_core::Result<()> {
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
    pub(super) fn batch(&self, shape: &Shape) -> candle_core::Result<usize> {
        let (b, c, h, w) = shape.dims4()?;
        if (c, h, w) != (self.channels, self.height, self.width) {
            candle_core::bail!("im2col: image {shape:?} does not match {self:?}")
        }
        Ok(b)
    }
}

/// Output positions `o < out_n` whose input index `o·s + k − p` lies inside `0..len`, as
/// `lo..hi` (one axis: `len` is `H` or `W`, `k` the kernel tap on that axis).
pub(super) fn valid_range(
    len: usize,
    out_n: usize,
    k: usize,
    s: usize,
    p: usize,
) -> (usize, usize) {
    let lo = p.saturating_sub(k).div_ceil(s).min(out_n);
    let hi = if len + p > k {
        ((len + p - k - 1) / s + 1).min(out_n)
    } else {
        0
    };
    (lo, hi.max(lo))
}

/// Where row `r` of the column matrix meets an image: its kernel tap row `i`, the output
/// columns `cols` whose input column lies inside the image (the first of them at input
/// column `iw0`) and likewise the output rows `rows`. `None` when no output column does.
struct RowSpan {
    i: usize,
    cols: std::ops::Range<usize>,
    iw0: usize,
    rows: std::ops::Range<usize>,
}

impl RowSpan {
    /// The spans of the first `k_h·k_w` rows, one per kernel tap: a row's span depends on
    /// its tap alone (row `r` has the span of tap `r mod k_h·k_w`), so the kernels work
    /// them out once per call instead of once per row and image.
    fn per_tap(g: &Im2ColGeometry) -> Vec<Option<Self>> {
        (0..g.kernel_h * g.kernel_w)
            .map(|t| Self::of(g, t))
            .collect()
    }

    fn of(g: &Im2ColGeometry, r: usize) -> Option<Self> {
        let (s, p) = (g.stride, g.padding);
        let (i, j) = ((r / g.kernel_w) % g.kernel_h, r % g.kernel_w);
        let (lo, hi) = valid_range(g.width, g.out_w(), j, s, p);
        if lo == hi {
            return None;
        }
        let (oh_lo, oh_hi) = valid_range(g.height, g.out_h(), i, s, p);
        Some(Self {
            i,
            cols: lo..hi,
            iw0: lo * s + j - p,
            rows: oh_lo..oh_hi,
        })
    }
}

/// Appends the `N` values of a column-matrix row with span `span` (`None`: the row lies
/// wholly in the padding) for the image `plane` to `dst`: the row zero-filled in one pass,
/// then the values read inside the image copied over it, a slice per output row (pushing
/// them one by one, interleaved with the padding, costs a capacity check per value).
fn push_im2col_block<T: Float>(
    plane: &[T],
    g: &Im2ColGeometry,
    (oh_n, ow_n): (usize, usize),
    span: Option<&RowSpan>,
    dst: &mut Vec<T>,
) {
    let (w, s, p) = (g.width, g.stride, g.padding);
    let start = dst.len();
    dst.resize(start + oh_n * ow_n, T::default());
    let Some(span) = span else {
        return;
    };
    let out = &mut dst[start..];
    let len = span.cols.len();
    for oh in span.rows.clone() {
        let src = &plane[(oh * s + span.i - p) * w + span.iw0..];
        let row = &mut out[oh * ow_n + span.cols.start..][..len];
        if s == 1 {
            row.copy_from_slice(&src[..len]);
        } else if s == 2 && src.len() >= 2 * len {
            // A constant stride the compiler turns into vector shuffles, unlike `step_by`.
            for (d, c) in row.iter_mut().zip(src.chunks_exact(2)) {
                *d = c[0];
            }
        } else {
            for (d, v) in row.iter_mut().zip(src.iter().step_by(s)) {
                *d = *v;
            }
        }
    }
}

/// Adds a row of the column matrix (`N` values in `src`) with span `span` (`None`: the
/// row lies wholly in the padding) into its image `plane`.
fn col2im_block<T: Float>(src: &[T], g: &Im2ColGeometry, span: Option<&RowSpan>, plane: &mut [T]) {
    let Some(span) = span else {
        return;
    };
    let (w, s, p, ow_n) = (g.width, g.stride, g.padding, g.out_w());
    let (iw0, len) = (span.iw0, span.cols.len());
    for oh in span.rows.clone() {
        let srow = &src[oh * ow_n..][..ow_n][span.cols.clone()];
        let drow = &mut plane[(oh * s + span.i - p) * w..][..w];
        if s == 1 {
            for (d, v) in drow[iw0..iw0 + len].iter_mut().zip(srow) {
                *d += *v;
            }
        } else if s == 2 && drow.len() - iw0 >= 2 * len {
            // A constant stride the compiler unrolls without `step_by`'s per-item checks.
            for (d, v) in drow[iw0..iw0 + 2 * len].chunks_exact_mut(2).zip(srow) {
                d[0] += *v;
            }
        } else {
            for (d, v) in drow[iw0..].iter_mut().step_by(s).zip(srow) {
                *d += *v;
            }
        }
    }
}

/// Appends the im2col of the `bc` images in `x` (`(bc, C, H, W)`, contiguous), the
/// `(K, bc·N)` matrix, to `cols` row by row: as whole stretches of the planes where the
/// geometry allows ([`Stretches`]), three taps per input row at stride 2 ([`Pairs`]), else
/// one output row at a time.
fn push_im2col<T: Float>(cols: &mut Vec<T>, x: &[T], bc: usize, g: &Im2ColGeometry) {
    cols.reserve(g.rows() * bc * g.pixels());
    if let Some(st) = Stretches::of(g) {
        return st.push_im2col(cols, x, bc);
    }
    if let Some(p) = Pairs::of(g) {
        return p.push_im2col(cols, x, bc);
    }
    let hw = g.height * g.width;
    let k2 = g.kernel_h * g.kernel_w;
    let spans = RowSpan::per_tap(g);
    let out = (g.out_h(), g.out_w());
    for r in 0..g.rows() {
        for bi in 0..bc {
            let plane = &x[(bi * g.channels + r / k2) * hw..][..hw];
            push_im2col_block(plane, g, out, spans[r % k2].as_ref(), cols);
        }
    }
}

/// col2im of a `(K, bc·N)` matrix added into `dx` (`(bc, C, H, W)`); parallel over image
/// planes when `par`. Where the geometry allows ([`Stretches`]) the rows are added as whole
/// stretches and their entries that read padding are zeroed on the way (the callers' column
/// matrices are scratch).
pub(super) fn col2im<T: Float>(
    cols: &mut [T],
    bc: usize,
    g: &Im2ColGeometry,
    dx: &mut [T],
    par: bool,
) {
    let (hw, n) = (g.height * g.width, g.pixels());
    if n == 0 || hw == 0 {
        return;
    }
    if !par {
        if let Some(st) = Stretches::of(g) {
            return st.col2im(cols, bc, dx);
        }
        if let Some(p) = Pairs::of(g) {
            return p.col2im(cols, bc, dx);
        }
    }
    let k2 = g.kernel_h * g.kernel_w;
    let spans = RowSpan::per_tap(g);
    let f = |(pi, plane): (usize, &mut [T])| {
        let (bi, c) = (pi / g.channels, pi % g.channels);
        for (t, span) in spans.iter().enumerate() {
            let r = c * k2 + t;
            col2im_block(&cols[(r * bc + bi) * n..][..n], g, span.as_ref(), plane);
        }
    };
    if par {
        dx.par_chunks_mut(hw).enumerate().for_each(f);
    } else {
        dx.chunks_mut(hw).enumerate().for_each(f);
    }
}

/// The stacked column matrix `[im2col(x_1); …; im2col(x_t); 1ᵀ]` `(Σ K_i + 1, bc·N)` of the
/// `bc` images in each `x_i` (whose convolutions share one output grid of `N` pixels); the
/// row of ones multiplies the bias column of the stacked weight.
pub(super) fn stacked_cols<T: Float>(inputs: &[(&[T], &Im2ColGeometry)], bc: usize) -> Vec<T> {
    let bn = bc * inputs.first().map_or(0, |(_, g)| g.pixels());
    let rows = inputs.iter().map(|(_, g)| g.rows()).sum::<usize>() + 1;
    let mut cols = Vec::with_capacity(rows * bn);
    for (x, g) in inputs {
        push_im2col(&mut cols, x, bc, g);
    }
    cols.resize(rows * bn, T::one());
    cols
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
        let shape = Shape::from((g.rows(), b * g.pixels()));
        let out = with_float!(self.name(), s.dtype(), T => {
            let x = contiguous::<T>(s, l, self.name())?;
            let mut cols = Vec::new();
            push_im2col(&mut cols, x, b, g);
            T::to_cpu_storage_owned(cols)
        });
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
        let n = g.pixels();
        if r != g.rows() || n == 0 || bn % n != 0 {
            candle_core::bail!("col2im: input {:?} does not match {g:?}", l.shape())
        }
        let b = bn / n;
        let out = with_float!(self.name(), s.dtype(), T => {
            let mut cols = contiguous::<T>(s, l, self.name())?.to_vec();
            let mut dx = vec![T::default(); b * g.image_len()];
            col2im(&mut cols, b, g, &mut dx, true);
            T::to_cpu_storage_owned(dx)
        });
        Ok((out, Shape::from((b, g.channels, g.height, g.width))))
    }

    fn bwd(&self, _: &Tensor, _: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1(Im2Col(self.0))?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use mpn_nn::SeededNormal;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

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

    /// A random valid geometry (up to 3 channels, 9 × 10 pixels, 3 × 3 taps, stride 3 and
    /// padding 2) and a batch size of 1–3; `None` when the draw is not a valid geometry.
    fn random_geometry(rng: &mut ChaCha8Rng) -> Option<(Im2ColGeometry, usize)> {
        let g = Im2ColGeometry {
            channels: rng.random_range(1..=3),
            height: rng.random_range(1..=9),
            width: rng.random_range(1..=10),
            kernel_h: rng.random_range(1..=3),
            kernel_w: rng.random_range(1..=3),
            stride: rng.random_range(1..=3),
            padding: rng.random_range(0..=2),
        };
        // One draw in four is conv1's form (three-wide taps at stride 2 on an even width),
        // which has a kernel of its own.
        let g = if rng.random_range(0..4) == 0 {
            Im2ColGeometry {
                stride: 2,
                kernel_w: 3,
                padding: 1,
                width: 2 * rng.random_range(1..=5),
                ..g
            }
        } else {
            g
        };
        g.check().is_ok().then(|| (g, rng.random_range(1..=3)))
    }

    /// Straight from the formula in [`Im2ColGeometry`]'s docs: `f(column-matrix index,
    /// image index)` for every element of the column matrix of `b` images that lies inside
    /// an image, rows in order, then images, then output pixels.
    fn formula_pairs(g: &Im2ColGeometry, b: usize, mut f: impl FnMut(usize, usize)) {
        let (oh_n, ow_n) = (g.out_h(), g.out_w());
        let n = oh_n * ow_n;
        for r in 0..g.rows() {
            let (c, i, j) = (
                r / (g.kernel_h * g.kernel_w),
                (r / g.kernel_w) % g.kernel_h,
                r % g.kernel_w,
            );
            for bi in 0..b {
                for oh in 0..oh_n {
                    for ow in 0..ow_n {
                        let (ih, iw) = (oh * g.stride + i, ow * g.stride + j);
                        let inside = (g.padding..g.padding + g.height).contains(&ih)
                            && (g.padding..g.padding + g.width).contains(&iw);
                        if inside {
                            let src = ((bi * g.channels + c) * g.height + ih - g.padding) * g.width
                                + iw
                                - g.padding;
                            f(r * b * n + bi * n + oh * ow_n + ow, src);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn im2col_matches_the_formula_on_both_paths() {
        // The op and the fused ops' stacked columns share one kernel;
        // both must match the per-element formula for every stride, padding and kernel.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut kernels = [0usize; 3];
        for _ in 0..200 {
            let Some((g, b)) = random_geometry(&mut rng) else {
                continue;
            };
            kernels[kernel(&g)] += 1;
            let x: Vec<f64> = (0..b * g.image_len())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let mut want = vec![0.0; g.rows() * b * g.pixels()];
            formula_pairs(&g, b, |col, src| want[col] = x[src]);
            let t =
                Tensor::from_slice(&x, (b, g.channels, g.height, g.width), &Device::Cpu).unwrap();
            let op = t.apply_op1(Im2Col(g)).unwrap().flatten_all().unwrap();
            assert_eq!(op.to_vec1::<f64>().unwrap(), want, "{g:?}");
            let stacked = stacked_cols(&[(&x, &g)], b);
            let (cols, ones) = stacked.split_at(want.len());
            assert_eq!(cols, want.as_slice(), "{g:?}");
            assert!(ones.iter().all(|v| *v == 1.0));
        }
        // All three kernels, the stretches, the pairs and the row-by-row one, were checked.
        assert!(kernels.iter().all(|n| *n >= 10), "{kernels:?}");
    }

    /// Which kernel im2col and col2im take for `g`: 0 the stretches, 1 the pairs, 2 the
    /// row-by-row one.
    fn kernel(g: &Im2ColGeometry) -> usize {
        match (Stretches::of(g), Pairs::of(g)) {
            (Some(_), _) => 0,
            (None, Some(_)) => 1,
            (None, None) => 2,
        }
    }

    #[test]
    fn col2im_matches_the_formula_bit_for_bit() {
        // Every column value added into its pixel, rows in order and each row's pixels in
        // order, as the kernels add them: the same sums to the bit for every stride, width,
        // padding and kernel, serial and parallel.
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut kernels = [0usize; 3];
        for _ in 0..300 {
            let Some((g, b)) = random_geometry(&mut rng) else {
                continue;
            };
            kernels[kernel(&g)] += 1;
            let cols: Vec<f32> = (0..g.rows() * b * g.pixels())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            // For any one pixel, rows in order: the order in which col2im adds.
            let mut want = vec![0f32; b * g.image_len()];
            formula_pairs(&g, b, |col, dst| want[dst] += cols[col]);
            for par in [false, true] {
                let mut got = vec![0f32; want.len()];
                col2im(&mut cols.clone(), b, &g, &mut got, par);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&want), "{g:?}, par = {par}");
            }
        }
        assert!(kernels.iter().all(|n| *n >= 10), "{kernels:?}");
    }

    #[test]
    fn col2im_is_the_adjoint_of_im2col() -> candle_core::Result<()> {
        let mut normal = SeededNormal::new(20);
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
        let x = normal.randn(0f64, 1., (2, 3, 5, 7), &dev)?;
        let c = normal.randn(0f64, 1., (g.rows(), 2 * g.out_h() * g.out_w()), &dev)?;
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
}
