//! Reading the f32 values of a CPU storage or tensor in place, for the custom ops here and
//! the optimizer's in-place passes (a `to_vec1` would copy the whole tensor first), and
//! candle's own row sum.

use candle_core::{CpuStorage, Layout, Shape, Storage, Tensor, WithDType};

/// The sum of `row` as candle sums a tensor's contiguous last dimension (its CPU reduction
/// kernel, `VecOps::vec_reduce_sum`, vectorised where the CPU allows): the custom ops that
/// must take candle's sums (FiLM's gradient, the softmax) call it. 0 for an empty row.
pub fn candle_row_sum<T: WithDType>(row: &[T]) -> T {
    let mut s = T::zero();
    if row.is_empty() {
        return s;
    }
    // SAFETY: the pointer and length are those of `row`, a live non-empty slice, and `s` is
    // a valid place to write one element: the contract of `VecOps::vec_reduce_sum`.
    #[allow(unsafe_code)]
    unsafe {
        T::vec_reduce_sum(row.as_ptr(), &mut s, row.len())
    };
    s
}

/// The contiguous f32 values of a CPU storage with layout `l`, or an error naming `op`.
pub fn values<'a>(s: &'a CpuStorage, l: &Layout, op: &str) -> candle_core::Result<&'a [f32]> {
    let (CpuStorage::F32(v), Some((a, b))) = (s, l.contiguous_offsets()) else {
        candle_core::bail!("{op}: expects a contiguous f32 CPU tensor")
    };
    Ok(&v[a..b])
}

/// [`values`], mutable: for the in-place ops (the optimizer's passes).
pub fn values_mut<'a>(
    s: &'a mut CpuStorage,
    l: &Layout,
    op: &str,
) -> candle_core::Result<&'a mut [f32]> {
    let (CpuStorage::F32(v), Some((a, b))) = (s, l.contiguous_offsets()) else {
        candle_core::bail!("{op}: expects a contiguous f32 CPU tensor")
    };
    Ok(&mut v[a..b])
}

/// `f` of the contiguous f32 values of the CPU tensor `t` (made contiguous first if it is
/// not), borrowed from its storage.
pub(crate) fn with_f32<R>(
    t: &Tensor,
    op: &str,
    f: impl FnOnce(&[f32]) -> candle_core::Result<R>,
) -> candle_core::Result<R> {
    let t = t.detach().contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cs) = &*storage else {
        candle_core::bail!("{op}: expects a contiguous CPU tensor")
    };
    f(values(cs, layout, op)?)
}

/// A copy of the contiguous f32 values of a CPU storage, with its shape: the forward pass of
/// the ops that are the identity on a precomputed input and carry a gradient of their own.
pub(crate) fn copied(
    s: &CpuStorage,
    l: &Layout,
    op: &str,
) -> candle_core::Result<(CpuStorage, Shape)> {
    Ok((
        CpuStorage::F32(values(s, l, op)?.to_vec()),
        l.shape().clone(),
    ))
}

/// The bits of a tensor's f32 values, for the tests' bit-for-bit comparisons.
#[cfg(test)]
pub(crate) fn bits(t: &Tensor) -> Vec<u32> {
    let v = t.flatten_all().and_then(|t| t.to_vec1::<f32>());
    v.map(|v| v.iter().map(|x| x.to_bits()).collect())
        .unwrap_or_default()
}
