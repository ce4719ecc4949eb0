//! Single-threaded matrix products on strided slices, for the custom ops' matmuls (the
//! convolutions' per-chunk products in `mpn-vision`, [`crate::Linear`]'s pieces).
//!
//! Each piece of an op's work already runs on a thread of its own (see [`crate::pool`]).
//! candle's `matmul` would wrap every product in tensors, zero-fill a fresh result and split
//! the product over the thread pool a second time; here the `gemm` crate (what candle's
//! matmul calls) writes straight into the caller's buffer, one thread per product. For operands of
//! the same strides the sums come out bit for bit as from candle's matmul: `gemm` blocks the
//! reduction axis by its length alone (at these sizes), whatever the threading.

use candle_core::{Result, WithDType};

/// A read-only strided matrix: element `(i, j)` is `data[i·rs + j·cs]`.
#[derive(Debug, Clone, Copy)]
pub struct Mat<'a, T> {
    data: &'a [T],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a, T> Mat<'a, T> {
    /// The `rows × cols` row-major matrix at the start of `data` with row stride `rs`.
    pub fn rows(data: &'a [T], rows: usize, cols: usize, rs: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            rs,
            cs: 1,
        }
    }

    /// Rows.
    pub fn rows_n(&self) -> usize {
        self.rows
    }

    /// Columns.
    pub fn cols_n(&self) -> usize {
        self.cols
    }

    /// The transpose of this matrix (no copy).
    pub fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            ..self
        }
    }

    /// Whether every element lies inside `data`.
    fn in_bounds(&self) -> bool {
        self.rows == 0
            || self.cols == 0
            || (self.rows - 1)
                .checked_mul(self.rs)
                .zip((self.cols - 1).checked_mul(self.cs))
                .and_then(|(a, b)| a.checked_add(b))
                .is_some_and(|last| last < self.data.len())
    }
}

/// `dst = a · b`, `dst` row-major with row stride `dst_rs` (its other elements untouched).
pub fn matmul_into<T: WithDType>(
    a: Mat<'_, T>,
    b: Mat<'_, T>,
    dst: &mut [T],
    dst_rs: usize,
) -> Result<()> {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    // SAFETY: `dst` is a live slice of `dst.len()` elements.
    #[allow(unsafe_code)]
    unsafe {
        product(a, b, dst.as_mut_ptr(), dst.len(), dst_rs)?
    };
    // The shapes are checked: an empty reduction gives a zero result.
    if k == 0 && n > 0 {
        for row in dst.chunks_mut(dst_rs.max(n)).take(m) {
            row[..n].fill(T::zero());
        }
    }
    Ok(())
}

/// `a · b` as a new row-major `(a.rows, b.cols)` vector, written once by the product (no
/// zero-filling first).
pub fn matmul<T: WithDType>(a: Mat<'_, T>, b: Mat<'_, T>) -> Result<Vec<T>> {
    let len = a.rows * b.cols;
    if a.cols == 0 {
        return Ok(vec![T::zero(); len]);
    }
    let mut dst = Vec::with_capacity(len);
    // SAFETY: the capacity holds `len` elements; with a non-empty reduction `product`
    // either fails (writing nothing, and the vector stays empty) or writes every element
    // of the `rows × cols` result at row stride `cols`, all `len` of them, before `set_len`.
    #[allow(unsafe_code)]
    unsafe {
        product(a, b, dst.as_mut_ptr(), len, b.cols)?;
        dst.set_len(len);
    }
    Ok(dst)
}

/// `dst = a · b` for a `dst` of `dst_len` elements at row stride `dst_rs`, elements outside
/// the `rows × cols` result untouched; a reduction of length 0 writes nothing.
///
/// One of the workspace's few `unsafe` places (docs/architecture.md lists them): `gemm`
/// takes raw pointers and strides.
///
/// # Safety
///
/// `dst` must be valid for writes of `dst_len` elements (they need not be initialized:
/// `gemm` never reads them).
#[allow(unsafe_code)]
unsafe fn product<T: WithDType>(
    a: Mat<'_, T>,
    b: Mat<'_, T>,
    dst: *mut T,
    dst_len: usize,
    dst_rs: usize,
) -> Result<()> {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let dst_fits = m == 0
        || n == 0
        || (m - 1)
            .checked_mul(dst_rs)
            .and_then(|last_row| last_row.checked_add(n))
            .is_some_and(|end| end <= dst_len);
    if b.rows != k || !a.in_bounds() || !b.in_bounds() || !dst_fits || (m > 1 && dst_rs < n) {
        candle_core::bail!(
            "mpn-conv gemm: ({m}×{k}) · ({}×{n}) into {dst_len} elements at row stride {dst_rs}",
            b.rows,
        )
    }
    if m == 0 || n == 0 || k == 0 {
        return Ok(());
    }
    // SAFETY: the checks above keep every element `gemm` reads inside `a.data` / `b.data`
    // and every element it writes inside the caller's `dst_len` elements (rows at
    // `dst_rs ≥ n`, so none overlap). `read_dst = false` with α = 0, β = 1: `dst = a·b`,
    // the old contents never read.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            false,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            T::zero(),
            T::one(),
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SeededNormal;
    use candle_core::Device;

    #[test]
    fn products_equal_candles_matmul_bit_for_bit() -> Result<()> {
        let mut normal = SeededNormal::new(1);
        // The ops' shapes: (C, K) · (K, bc·N), the transposed forms of the backward pass,
        // a reduction long enough to be blocked, and a destination with a wider row stride.
        let dev = Device::Cpu;
        for &(m, k, n) in &[(16, 37, 2304), (64, 609, 300), (7, 1100, 33), (1, 5, 1)] {
            let a = normal.randn(0f32, 1., (m, k), &dev)?;
            let b = normal.randn(0f32, 1., (k, n), &dev)?;
            let want = a.matmul(&b)?.flatten_all()?.to_vec1::<f32>()?;
            let (av, bv) = (a.flatten_all()?.to_vec1()?, b.flatten_all()?.to_vec1()?);
            let got = matmul(Mat::rows(&av, m, k, k), Mat::rows(&bv, k, n, n))?;
            assert_eq!(got, want, "{m}×{k}×{n}");
            // bᵀ stored row-major, used transposed (as the backward pass does): equal to
            // candle's matmul on the same strided view (`gemm`'s path depends on strides).
            let bt = b.t()?.contiguous()?;
            let want_t = a.matmul(&bt.t()?)?.flatten_all()?.to_vec1::<f32>()?;
            let btv = bt.flatten_all()?.to_vec1::<f32>()?;
            let got = matmul(Mat::rows(&av, m, k, k), Mat::rows(&btv, n, k, k).t())?;
            assert_eq!(got, want_t, "{m}×{k}×{n} transposed");
            let mut wide = vec![-7f32; m * (n + 3)];
            matmul_into(
                Mat::rows(&av, m, k, k),
                Mat::rows(&bv, k, n, n),
                &mut wide,
                n + 3,
            )?;
            for (i, row) in wide.chunks(n + 3).enumerate() {
                assert_eq!(&row[..n], &want[i * n..(i + 1) * n]);
                assert!(row[n..].iter().all(|v| *v == -7.0), "padding written");
            }
        }
        Ok(())
    }

    #[test]
    fn mismatched_shapes_are_errors() {
        let a = [1f64; 6];
        assert!(matmul(Mat::rows(&a, 2, 3, 3), Mat::rows(&a, 2, 3, 3)).is_err());
        assert!(matmul(Mat::rows(&a, 2, 3, 4), Mat::rows(&a, 3, 2, 2)).is_err());
        let mut small = [0f64; 3];
        assert!(matmul_into(
            Mat::rows(&a, 2, 3, 3),
            Mat::rows(&a, 3, 2, 2),
            &mut small,
            2
        )
        .is_err());
        // A row stride whose end overflows is an error, not a wrapped-around bound.
        let mut big = [0f64; 4];
        let (a2, b2) = (Mat::rows(&a, 2, 3, 3), Mat::rows(&a, 3, 2, 2));
        assert!(matmul_into(a2, b2, &mut big, usize::MAX).is_err());
        assert_eq!(
            matmul(Mat::rows(&a, 2, 3, 3), Mat::rows(&a, 3, 2, 2)).unwrap(),
            vec![3.0; 4]
        );
        // An empty reduction is a zero result, written or allocated.
        let empty: [f64; 0] = [];
        let (a0, b0) = (Mat::rows(&empty, 2, 0, 0), Mat::rows(&empty, 0, 2, 2));
        assert_eq!(matmul(a0, b0).unwrap(), vec![0.0; 4]);
        let mut dst = [5.0; 4];
        matmul_into(a0, b0, &mut dst, 2).unwrap();
        assert_eq!(dst, [0.0; 4]);
    }
}
