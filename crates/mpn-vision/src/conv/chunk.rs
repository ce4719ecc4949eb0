//! Chunks of the batch, and the layout changes between a chunk's `(C, bc·N)` matmul
//! matrices and its `(bc, C, N)` images, shared by the fused ops.

use candle_core::Tensor;

use super::Float;

/// Target size in bytes of one chunk's column matrix (the per-core L2 cache is 2 MiB here;
/// larger chunks also mean fewer matmul calls, each of which has a fixed cost in candle).
pub const CHUNK_BYTES: usize = 2 * 1024 * 1024;

/// Images per chunk of a batch of `batch` images whose largest column matrix has `rows`
/// rows of `n` pixels per image, `elem` bytes each: about [`CHUNK_BYTES`] of columns, and
/// at least two chunks per thread.
pub(super) fn chunk_images(batch: usize, rows: usize, n: usize, elem: usize) -> usize {
    let per_image = rows.saturating_mul(n).saturating_mul(elem).max(1);
    let by_cache = (CHUNK_BYTES / per_image).max(1);
    let by_threads = batch.div_ceil(2 * rayon::current_num_threads()).max(1);
    by_cache.min(by_threads)
}

/// `(C, bc·N)` matmul result `y` → `(bc, C, N)` images in `dst`, through a ReLU if `relu`.
pub(super) fn to_images<T: Float>(
    y: &[T],
    c: usize,
    bc: usize,
    n: usize,
    relu: bool,
    dst: &mut [T],
) {
    let zero = T::default();
    for (blk, d) in dst.chunks_exact_mut(n).enumerate() {
        let (bi, co) = (blk / c, blk % c);
        let src = &y[(co * bc + bi) * n..][..n];
        if relu {
            for (d, v) in d.iter_mut().zip(src) {
                *d = if *v > zero { *v } else { zero };
            }
        } else {
            d.copy_from_slice(src);
        }
    }
}

/// `(bc, C, N)` gradient images `g`, zeroed where `mask` (same layout, e.g. a ReLU's
/// output) is not positive → the `(C, bc·N)` matrix.
pub(super) fn to_matrix<T: Float>(
    g: &[T],
    mask: Option<&[T]>,
    c: usize,
    bc: usize,
    n: usize,
) -> Vec<T> {
    let zero = T::default();
    let mut d = Vec::with_capacity(c * bc * n);
    for co in 0..c {
        for bi in 0..bc {
            let off = (bi * c + co) * n;
            let g = &g[off..off + n];
            match mask {
                Some(m) => {
                    d.extend(
                        g.iter()
                            .zip(&m[off..off + n])
                            .map(|(g, m)| if *m > zero { *g } else { zero }),
                    )
                }
                None => d.extend_from_slice(g),
            }
        }
    }
    d
}

/// Sums per-chunk `(K, C)` weight-gradient parts in chunk order and returns the transposed
/// `(C, K)` sum (`None` for no parts).
pub(super) fn sum_transposed(
    parts: impl Iterator<Item = Tensor>,
) -> candle_core::Result<Option<Tensor>> {
    let mut acc: Option<Tensor> = None;
    for p in parts {
        acc = Some(match acc {
            None => p,
            Some(a) => (a + p)?,
        });
    }
    acc.map(|a| a.t()?.contiguous()).transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_cover_the_batch() {
        // A 3×3 convolution of 16 channels on 32×32 images: K = 16·9 + 1 rows.
        for b in [1, 2, 3, 7, 32, 33] {
            let c = chunk_images(b, 16 * 9 + 1, 32 * 32, 4);
            assert!(c >= 1 && c <= b, "b={b} chunk={c}");
        }
        // Absurd sizes give one image per chunk instead of overflowing.
        assert_eq!(chunk_images(5, usize::MAX, 2, 8), 1);
    }

    #[test]
    fn layout_changes_are_inverse_and_mask() {
        // (C, bc·N) → (bc, C, N) → (C, bc·N) without a mask is the identity.
        let (c, bc, n) = (3, 2, 4);
        let y: Vec<f64> = (0..c * bc * n).map(|v| v as f64 - 10.0).collect();
        let mut img = vec![0.0; y.len()];
        to_images(&y, c, bc, n, false, &mut img);
        assert_eq!(img[n..2 * n], y[2 * n..3 * n], "image 0, channel 1");
        assert_eq!(to_matrix(&img, None, c, bc, n), y);
        let mut relu = vec![0.0; y.len()];
        to_images(&y, c, bc, n, true, &mut relu);
        assert!(relu.iter().zip(&img).all(|(r, v)| *r == v.max(0.0)));
        let masked = to_matrix(&img, Some(&relu), c, bc, n);
        assert!(masked
            .iter()
            .zip(&y)
            .all(|(m, v)| *m == if *v > 0.0 { *v } else { 0.0 }));
    }
}
