//! Three-wide taps at stride 2 as one pass over each input row: the fast path of im2col
//! and col2im for conv1 (3 × 3, stride 2, padding 1) on images of even width.
//!
//! There, output column `ow` of the taps `j = 0, 1, 2` reads input column `2·ow + j − 1`:
//! tap 1 reads the row's even columns, tap 2 its odd ones, and tap 0 the odd ones again one
//! output column later (its first reads the padding). So one deinterleaving pass over an
//! input row gives the three taps' output rows, instead of three strided gathers of a few
//! dozen values each, where the row-by-row kernel spends more on each row's set-up than on
//! its values. col2im adds them back the same way, each pixel's terms in the order of the
//! column matrix's rows (tap 0 before tap 2), so the sums are those of the row-by-row kernel
//! to the bit.

use super::im2col::{valid_range, Im2ColGeometry};
use super::Float;

/// A geometry with the pair form: stride 2, three-wide taps, padding 1, even width.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pairs {
    g: Im2ColGeometry,
}

impl Pairs {
    /// The pair form of `g`; `None` for other geometries (the row-by-row kernels).
    pub(super) fn of(g: &Im2ColGeometry) -> Option<Self> {
        let fits = g.stride == 2
            && g.kernel_w == 3
            && g.padding == 1
            && g.width >= 2
            && g.width.is_multiple_of(2)
            && g.out_h() > 0;
        fits.then_some(Self { g: *g })
    }

    /// The output rows that tap row `i` reads inside the image.
    fn rows(&self, i: usize) -> std::ops::Range<usize> {
        let g = &self.g;
        let (lo, hi) = valid_range(g.height, g.out_h(), i, 2, 1);
        lo..hi
    }

    /// Appends the im2col of the `bc` images in `x` (`(bc, C, H, W)`) to `cols`: the
    /// `(K, bc·N)` matrix.
    pub(super) fn push_im2col<T: Float>(&self, cols: &mut Vec<T>, x: &[T], bc: usize) {
        let g = &self.g;
        let (w, hw, n, ow_n) = (g.width, g.height * g.width, g.pixels(), g.out_w());
        let base = cols.len();
        cols.resize(base + g.rows() * bc * n, T::default());
        // Rows `3·(c·k_h + i) + j`: one group of three per channel and tap row.
        for (gi, group) in cols[base..].chunks_exact_mut(3 * bc * n).enumerate() {
            let (c, i) = (gi / g.kernel_h, gi % g.kernel_h);
            let (t0, rest) = group.split_at_mut(bc * n);
            let (t1, t2) = rest.split_at_mut(bc * n);
            for bi in 0..bc {
                let plane = &x[(bi * g.channels + c) * hw..][..hw];
                let (t0, t1, t2) = (
                    &mut t0[bi * n..][..n],
                    &mut t1[bi * n..][..n],
                    &mut t2[bi * n..][..n],
                );
                for oh in self.rows(i) {
                    let src = &plane[(2 * oh + i - 1) * w..][..w];
                    let out = oh * ow_n..(oh + 1) * ow_n;
                    let (even, odd) = (&mut t1[out.clone()], &mut t2[out.clone()]);
                    for ((pair, e), o) in src.chunks_exact(2).zip(even).zip(odd) {
                        *e = pair[0];
                        *o = pair[1];
                    }
                    t0[out.start + 1..out.end].copy_from_slice(&t2[out.start..out.end - 1]);
                }
            }
        }
    }

    /// Adds the `(K, bc·N)` column matrix `cols` into `dx` (`(bc, C, H, W)`); entries that
    /// read padding are not read.
    pub(super) fn col2im<T: Float>(&self, cols: &[T], bc: usize, dx: &mut [T]) {
        let g = &self.g;
        let (w, hw, n, ow_n) = (g.width, g.height * g.width, g.pixels(), g.out_w());
        for (pi, plane) in dx.chunks_exact_mut(hw).enumerate() {
            let (bi, c) = (pi / g.channels, pi % g.channels);
            for i in 0..g.kernel_h {
                let r0 = 3 * (c * g.kernel_h + i);
                let tap = |j: usize| &cols[((r0 + j) * bc + bi) * n..][..n];
                let (t0, t1, t2) = (tap(0), tap(1), tap(2));
                for oh in self.rows(i) {
                    let row = &mut plane[(2 * oh + i - 1) * w..][..w];
                    let out = oh * ow_n..(oh + 1) * ow_n;
                    let (a0, a1, a2) = (&t0[out.clone()], &t1[out.clone()], &t2[out]);
                    let (body, last) = row.split_at_mut(w - 2);
                    // Column 2·ow + 1 takes tap 0 of output column ow + 1, then tap 2 of ow.
                    let terms = a1.iter().zip(a2).zip(&a0[1..]);
                    for (pair, ((v1, v2), v0)) in body.chunks_exact_mut(2).zip(terms) {
                        pair[0] += *v1;
                        pair[1] = pair[1] + *v0 + *v2;
                    }
                    last[0] += a1[ow_n - 1];
                    last[1] += a2[ow_n - 1];
                }
            }
        }
    }
}
