//! Reading a CPU tensor's values in place, for the custom ops' backward passes (a
//! `to_vec1` would copy the whole tensor first).

use candle_core::{Storage, Tensor};

/// `f` of the contiguous f32 values of the CPU tensor `t` (made contiguous first if it is
/// not), borrowed from its storage.
pub(crate) fn with_f32<R>(
    t: &Tensor,
    op: &str,
    f: impl FnOnce(&[f32]) -> candle_core::Result<R>,
) -> candle_core::Result<R> {
    let t = t.detach().contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let (Storage::Cpu(cs), Some((a, b))) = (&*storage, layout.contiguous_offsets()) else {
        candle_core::bail!("{op}: expects a contiguous CPU tensor")
    };
    f(&cs.as_slice::<f32>()?[a..b])
}
