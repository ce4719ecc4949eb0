//! Chunks of the batch, and the layout changes between a chunk's `(C, bc·N)` matmul
//! matrices and its `(bc, C, N)` images, shared by the fused ops.

use candle_core::Tensor;

use super::Float;
use mpn_nn::gemm::{matmul, matmul_into, Mat};

/// Target size in bytes of one chunk's column matrix in the backward pass. Fixed, not read
/// off the machine: a chunk's weight gradient is one product over its columns, so the chunk
/// size is part of the training arithmetic, which should not depend on a cache size.
pub const CHUNK_BYTES: usize = 2 * 1024 * 1024;

/// Which pass a chunk size is for (see [`chunk_images`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Pass {
    Forward,
    Backward,
}

/// Target size in bytes of one chunk's column matrix: in the forward pass the core's L2
/// cache as `gemm` detects it (the columns are written and then read straight back by the
/// products, whose sums do not depend on the chunking), in the backward pass
/// [`CHUNK_BYTES`].
fn target_bytes(pass: Pass) -> usize {
    match pass {
        Pass::Forward => gemm_common::cache::CACHE_INFO[1]
            .cache_bytes
            .clamp(64 * 1024, CHUNK_BYTES),
        Pass::Backward => CHUNK_BYTES,
    }
}

/// Images per chunk of a batch of `batch` images whose largest column matrix has `rows`
/// rows of `n` pixels per image, `elem` bytes each: about [`target_bytes`] of columns, and
/// at least two chunks per thread.
pub(super) fn chunk_images(batch: usize, rows: usize, n: usize, elem: usize, pass: Pass) -> usize {
    let per_image = rows.saturating_mul(n).saturating_mul(elem).max(1);
    let by_cache = (target_bytes(pass) / per_image).max(1);
    let by_threads = batch.div_ceil(2 * super::pool::threads()).max(1);
    by_cache.min(by_threads)
}

/// `[relu](W · cols)` of a chunk of `bc` images (`cols` `(K, bc·N)`, `W` `(C, K)`) written
/// straight into its `(bc, C, N)` images `dst`, one product per image.
pub(super) fn images_product<T: Float>(
    w: Mat<'_, T>,
    cols: &[T],
    bc: usize,
    n: usize,
    relu: bool,
    dst: &mut [T],
) -> candle_core::Result<()> {
    let (c, k) = (w.rows_n(), w.cols_n());
    for (bi, img) in dst.chunks_exact_mut(c * n).take(bc).enumerate() {
        let x = cols.get(bi * n..).unwrap_or_default();
        matmul_into(w, Mat::rows(x, k, n, bc * n), img, n)?;
    }
    if relu {
        let zero = T::default();
        for v in dst.iter_mut() {
            *v = if *v > zero { *v } else { zero };
        }
    }
    Ok(())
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

/// One chunk's weight-gradient part `cols · dᵀ` `(K, C)`, with `cols()` its `(K, bc·N)`
/// stacked columns and `d` its `(C, bc·N)` output gradient; `None` unless `want`.
pub(super) fn weight_grad_part<T: Float>(
    want: bool,
    k: usize,
    d: Mat<'_, T>,
    cols: impl FnOnce() -> Vec<T>,
) -> candle_core::Result<Option<Vec<T>>> {
    if !want {
        return Ok(None);
    }
    let bn = d.cols_n();
    Ok(Some(matmul(Mat::rows(&cols(), k, bn, bn), d.t())?))
}

/// Sums the chunks' `(K, C)` weight-gradient parts (those present) in chunk order and
/// returns the transposed `(C, K)` sum (`None` for no parts).
pub(super) fn sum_transposed<T: Float>(
    parts: Vec<Option<Vec<T>>>,
    (k, c): (usize, usize),
) -> candle_core::Result<Option<Tensor>> {
    let dev = candle_core::Device::Cpu;
    let mut acc: Option<Tensor> = None;
    for p in parts.into_iter().flatten() {
        let p = Tensor::from_vec(p, (k, c), &dev)?;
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
        for (b, pass) in [1, 2, 3, 7, 32, 33]
            .into_iter()
            .zip([Pass::Forward, Pass::Backward].into_iter().cycle())
        {
            let c = chunk_images(b, 16 * 9 + 1, 32 * 32, 4, pass);
            assert!(c >= 1 && c <= b, "b={b} chunk={c}");
        }
        // Absurd sizes give one image per chunk instead of overflowing.
        assert_eq!(chunk_images(5, usize::MAX, 2, 8, Pass::Forward), 1);
    }

    #[test]
    fn images_product_and_to_matrix_change_layouts() -> candle_core::Result<()> {
        // W (C, K) · cols (K, bc·N) lands as (bc, C, N) images; to_matrix takes images back
        // to the (C, bc·N) layout, zeroed where the mask is not positive.
        let (c, k, bc, n) = (3, 2, 2, 4);
        let w: Vec<f64> = (0..c * k).map(|v| v as f64 - 2.5).collect();
        let cols: Vec<f64> = (0..k * bc * n).map(|v| (v as f64 * 0.7).sin()).collect();
        let y = |co: usize, col: usize| {
            (0..k)
                .map(|r| w[co * k + r] * cols[r * bc * n + col])
                .sum::<f64>()
        };
        let mut img = vec![0.0; c * bc * n];
        images_product(Mat::rows(&w, c, k, k), &cols, bc, n, false, &mut img)?;
        let mut relu = vec![0.0; c * bc * n];
        images_product(Mat::rows(&w, c, k, k), &cols, bc, n, true, &mut relu)?;
        let mut mat = vec![0.0; c * bc * n];
        for bi in 0..bc {
            for co in 0..c {
                for p in 0..n {
                    let want = y(co, bi * n + p);
                    let i = (bi * c + co) * n + p;
                    assert!(
                        (img[i] - want).abs() < 1e-12,
                        "image {bi}, channel {co}, pixel {p}"
                    );
                    assert_eq!(relu[i], img[i].max(0.0));
                    mat[co * bc * n + bi * n + p] = img[i];
                }
            }
        }
        assert_eq!(to_matrix(&img, None, c, bc, n), mat);
        let masked = to_matrix(&img, Some(&relu), c, bc, n);
        assert!(masked
            .iter()
            .zip(&mat)
            .all(|(m, v)| *m == if *v > 0.0 { *v } else { 0.0 }));
        Ok(())
    }
}
