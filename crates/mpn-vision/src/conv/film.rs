//! FiLM (Perez et al. 2018) on `(bc, C, N)` images inside the fused block op, forward and
//! backward, with the same arithmetic as candle's broadcast ops; and the candle form
//! the op falls back to elsewhere.

use candle_core::Tensor;

use super::Float;

/// `v ← f(v, 1 + γ, β)` for every value `v` of `(bc, C, N)` images, with `film` the
/// images' `(bc, 2C)` rows `[γ | β]`.
fn per_plane<T: Float>(images: &mut [T], film: &[T], c: usize, n: usize, f: impl Fn(T, T, T) -> T) {
    let one = T::one();
    for (img, fr) in images.chunks_exact_mut(c * n).zip(film.chunks_exact(2 * c)) {
        for (co, plane) in img.chunks_exact_mut(n).enumerate() {
            let (g, b) = (fr[co] + one, fr[c + co]);
            for v in plane.iter_mut() {
                *v = f(*v, g, b);
            }
        }
    }
}

/// FiLM in place: `v ← v · (1 + γ) + β`. Two roundings, a product then a sum, as candle's
/// `broadcast_mul` followed by `broadcast_add` (no fused multiply-add).
pub(super) fn film_in_place<T: Float>(images: &mut [T], film: &[T], c: usize, n: usize) {
    per_plane(images, film, c, n, |v, g, b| v * g + b);
}

/// The gradient through FiLM to its input images, in place: `dy ← dy · (1 + γ)`.
pub(super) fn film_scale_in_place<T: Float>(dy: &mut [T], film: &[T], c: usize, n: usize) {
    per_plane(dy, film, c, n, |v, g, _| v * g);
}

/// The gradient of the FiLM input `(bc, 2C)` rows `[Σ dy·y | Σ dy]` over each image's
/// channel planes, summed as candle sums the same products over a tensor's last dimension
/// (its `vec_reduce_sum`), so training takes the sums candle's own FiLM graph would take.
pub(super) fn film_grad<T: Float>(dy: &[T], y: &[T], c: usize, n: usize) -> Vec<T> {
    let mut out = vec![T::default(); dy.len() / (c * n).max(1) * 2 * c];
    let mut prod = vec![T::default(); n];
    let planes = dy.chunks_exact(n).zip(y.chunks_exact(n));
    for (i, (d, y)) in planes.enumerate() {
        let (bi, co) = (i / c, i % c);
        for ((p, d), y) in prod.iter_mut().zip(d).zip(y) {
            *p = *d * *y;
        }
        out[bi * 2 * c + co] = mpn_nn::candle_row_sum(&prod);
        out[bi * 2 * c + c + co] = mpn_nn::candle_row_sum(d);
    }
    out
}

/// FiLM with candle's ops: `y` `(B, C, h, w)`, `film` `(B, 2C)` rows `[γ | β]`.
pub(super) fn film_candle(y: &Tensor, film: &Tensor) -> candle_core::Result<Tensor> {
    let (b, c, _, _) = y.dims4()?;
    let gamma = (film.narrow(1, 0, c)? + 1.0)?.reshape((b, c, 1, 1))?;
    let beta = film.narrow(1, c, c)?.reshape((b, c, 1, 1))?;
    y.broadcast_mul(&gamma)?.broadcast_add(&beta)
}
