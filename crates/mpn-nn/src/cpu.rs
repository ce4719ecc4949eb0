//! Reading the f32 values of a CPU storage or tensor in place, for the custom ops (a
//! `to_vec1` would copy the whole tensor first).

use candle_core::{CpuStorage, Layout, Storage, Tensor};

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
