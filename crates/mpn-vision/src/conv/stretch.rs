//! Column-matrix rows as whole stretches of a plane: the fast path of im2col and col2im.
//!
//! A row of the column matrix is one kernel tap's view of an image plane. At stride 1 with
//! output rows as wide as input rows (a "same" convolution), that view is the plane shifted
//! by a constant offset, so the row is one contiguous copy (im2col) or add (col2im) of a
//! stretch of the plane, with only the positions that fall into the padding set apart,
//! instead of one short copy or add per output row. The values are those of the
//! row-by-row kernels, added in the same order. (Strided convolutions read every `s`-th
//! pixel; splitting their planes into phase planes to get the same form was measured
//! slower than reading them row by row, docs/performance.md; conv1's form has a fast path
//! of its own in `pairs`.)

use std::ops::Range;

use super::im2col::Im2ColGeometry;
use super::Float;

/// One kernel tap: it reads the plane at `shift` elements from each output position;
/// `rows` × `cols` are the output positions that read inside the image.
#[derive(Debug, Clone)]
struct Tap {
    shift: isize,
    rows: Range<usize>,
    cols: Range<usize>,
}

impl Tap {
    /// The output positions from the first to the last valid one, as a flat range of the
    /// `(H_out, W_out)` output (`None` when the tap reads only padding).
    fn stretch(&self, ow_n: usize) -> Option<Range<usize>> {
        if self.rows.is_empty() || self.cols.is_empty() {
            return None;
        }
        let start = self.rows.start * ow_n + self.cols.start;
        Some(start..(self.rows.end - 1) * ow_n + self.cols.end)
    }

    /// Where the stretch `s` lies in the plane.
    fn source(&self, s: &Range<usize>) -> Range<usize> {
        let start = s.start.saturating_add_signed(self.shift);
        start..start + s.len()
    }

    /// Zeroes the positions of the stretch `s` (held in `block`, from its start) that read
    /// padding: the first and last columns of its rows outside `cols`.
    fn zero_edges<T: Float>(&self, s: &Range<usize>, ow_n: usize, block: &mut [T]) {
        let zero = T::default();
        // One edge column at a time, as a strided run down the tap's rows: the edges are a
        // position or two wide, too short for `fill`.
        for e in (0..self.cols.start).chain(self.cols.end..ow_n) {
            // Rows `oh` with `s.start ≤ oh·W_out + e < s.end`.
            let first = s
                .start
                .saturating_sub(e)
                .div_ceil(ow_n)
                .max(self.rows.start);
            let end = s.end.saturating_sub(e).div_ceil(ow_n).min(self.rows.end);
            if first >= end {
                continue;
            }
            let at = first * ow_n + e - s.start;
            for v in block[at..].iter_mut().step_by(ow_n).take(end - first) {
                *v = zero;
            }
        }
    }
}

/// A geometry's taps as stretches of its planes; see the module docs.
#[derive(Debug, Clone)]
pub(super) struct Stretches {
    g: Im2ColGeometry,
    /// Per tap, in the column matrix's row order within a channel.
    taps: Vec<Tap>,
}

/// Output positions `o < out_n` with `0 ≤ o + d < len`.
fn valid(out_n: usize, d: isize, len: usize) -> Range<usize> {
    let lo = usize::try_from(-d).unwrap_or(0).min(out_n);
    let hi = if d >= 0 {
        len.saturating_sub(d.unsigned_abs())
    } else {
        len.saturating_add(d.unsigned_abs())
    }
    .min(out_n);
    lo..hi.max(lo)
}

impl Stretches {
    /// The stretch form of `g`: stride 1 with `W_out = W`; `None` otherwise (those take
    /// the row-by-row kernels).
    pub(super) fn of(g: &Im2ColGeometry) -> Option<Self> {
        let (oh_n, ow_n) = (g.out_h(), g.out_w());
        if g.stride != 1 || ow_n != g.width || oh_n == 0 {
            return None;
        }
        let (p, w) = (
            isize::try_from(g.padding).ok()?,
            isize::try_from(ow_n).ok()?,
        );
        let mut taps = Vec::with_capacity(g.kernel_h * g.kernel_w);
        for i in 0..g.kernel_h {
            for j in 0..g.kernel_w {
                // Output (oh, ow) reads input (oh + dh, ow + dw).
                let dh = isize::try_from(i).ok()? - p;
                let dw = isize::try_from(j).ok()? - p;
                taps.push(Tap {
                    shift: dh * w + dw,
                    rows: valid(oh_n, dh, g.height),
                    cols: valid(ow_n, dw, g.width),
                });
            }
        }
        Some(Self { g: *g, taps })
    }

    /// Appends the im2col of the `bc` images in `x` (`(bc, C, H, W)`) to `cols`, row by
    /// row: the `(K, bc·N)` matrix.
    pub(super) fn push_im2col<T: Float>(&self, cols: &mut Vec<T>, x: &[T], bc: usize) {
        let g = &self.g;
        let (hw, n, ow_n) = (g.height * g.width, g.pixels(), g.out_w());
        let zero = T::default();
        for c in 0..g.channels {
            for tap in &self.taps {
                for bi in 0..bc {
                    let Some(s) = tap.stretch(ow_n) else {
                        cols.resize(cols.len() + n, zero);
                        continue;
                    };
                    let plane = &x[(bi * g.channels + c) * hw..][..hw];
                    cols.resize(cols.len() + s.start, zero);
                    let b0 = cols.len();
                    cols.extend_from_slice(&plane[tap.source(&s)]);
                    tap.zero_edges(&s, ow_n, &mut cols[b0..]);
                    cols.resize(cols.len() + n - s.end, zero);
                }
            }
        }
    }

    /// Adds the `(K, bc·N)` column matrix `cols` into `dx` (`(bc, C, H, W)`); the entries
    /// of `cols` that read padding are set to zero on the way.
    pub(super) fn col2im<T: Float>(&self, cols: &mut [T], bc: usize, dx: &mut [T]) {
        let g = &self.g;
        let (hw, n, ow_n) = (g.height * g.width, g.pixels(), g.out_w());
        let k2 = self.taps.len();
        for (pi, plane) in dx.chunks_exact_mut(hw).enumerate() {
            let (bi, c) = (pi / g.channels, pi % g.channels);
            for (t, tap) in self.taps.iter().enumerate() {
                let Some(s) = tap.stretch(ow_n) else {
                    continue;
                };
                let row = &mut cols[((c * k2 + t) * bc + bi) * n..][..n][s.clone()];
                tap.zero_edges(&s, ow_n, row);
                for (d, v) in plane[tap.source(&s)].iter_mut().zip(row.iter()) {
                    *d += *v;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geo(k: usize, stride: usize, padding: usize) -> Im2ColGeometry {
        Im2ColGeometry {
            channels: 3,
            height: 9,
            width: 7,
            kernel_h: k,
            kernel_w: k,
            stride,
            padding,
        }
    }

    #[test]
    fn same_convolutions_take_the_stretch_path() {
        // conv2 (3 × 3, stride 1, padding 1) and 1 × 1 kernels do; strided kernels and a
        // 3 × 3 kernel without padding (narrower output rows) do not.
        assert!(Stretches::of(&geo(3, 1, 1)).is_some());
        assert!(Stretches::of(&geo(1, 1, 0)).is_some());
        assert!(Stretches::of(&geo(5, 1, 2)).is_some());
        assert!(Stretches::of(&geo(3, 2, 1)).is_none());
        assert!(Stretches::of(&geo(1, 2, 0)).is_none());
        assert!(Stretches::of(&geo(3, 1, 0)).is_none());
    }
}
