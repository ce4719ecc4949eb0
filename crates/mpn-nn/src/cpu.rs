//! Reading the f32 values of a CPU storage or tensor in place, for the custom ops (a
//! `to_vec1` would copy the whole tensor first), and candle's own row sum.

use candle_core::{CpuStorage, Layout, Storage, Tensor, WithDType};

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
pub(crate) fn values<'a>(
    s: &'a CpuStorage,
    l: &Layout,
    op: &str,
) -> candle_core::Result<&'a [f32]> {
    let Some((a, b)) = l.contiguous_offsets() else {
        candle_core::bail!("{op}: expects a contiguous CPU tensor")
    };
    Ok(&s.as_slice::<f32>()?[a..b])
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
