//! [`cat_channels`]: channel concatenation whose backward pass skips constant inputs.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor, WithDType};

use super::{contiguous, runs_custom_ops, Float};

/// Concatenation of two `(B, C_i, H, W)` tensors along the channel axis, as a custom op whose
/// backward pass returns a gradient only for the inputs that track one (candle's `cat`
/// accumulates a zero-filled gradient for every input, e.g. for a constant image).
#[derive(Debug, Clone, Copy)]
struct CatChannels;

/// Per image, the `p1` values of `a` followed by the `p2` values of `b`.
fn interleave<T: Float>(a: &[T], b: &[T], p1: usize, p2: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(a.len() + b.len());
    for (x, y) in a.chunks_exact(p1.max(1)).zip(b.chunks_exact(p2.max(1))) {
        out.extend_from_slice(x);
        out.extend_from_slice(y);
    }
    out
}

impl CustomOp2 for CatChannels {
    fn name(&self) -> &'static str {
        "mpn-cat-channels"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, c1, h, w) = l1.shape().dims4()?;
        let (b2, c2, h2, w2) = l2.shape().dims4()?;
        if (b, h, w) != (b2, h2, w2) {
            candle_core::bail!("cat_channels: {:?} and {:?} differ", l1.shape(), l2.shape())
        }
        let (p1, p2) = (c1 * h * w, c2 * h * w);
        let name = self.name();
        let out = with_float!(name, s1.dtype(), T => {
            let (a, b) = (contiguous::<T>(s1, l1, name)?, contiguous::<T>(s2, l2, name)?);
            T::to_cpu_storage_owned(interleave(a, b, p1, p2))
        });
        Ok((out, Shape::from((b, c1 + c2, h, w))))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let c1 = a.dim(1)?;
        let ga = if a.track_op() {
            Some(grad.narrow(1, 0, c1)?.contiguous()?)
        } else {
            None
        };
        let gb = if b.track_op() {
            Some(grad.narrow(1, c1, b.dim(1)?)?.contiguous()?)
        } else {
            None
        };
        Ok((ga, gb))
    }
}

/// `cat([a, b], 1)` for `(B, C_i, H, W)` tensors, computing gradients only for inputs that need
/// them (on the CPU with f32/f64; `Tensor::cat` elsewhere).
pub fn cat_channels(a: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    if !runs_custom_ops(a) || a.dtype() != b.dtype() {
        return Tensor::cat(&[a, b], 1);
    }
    a.contiguous()?.apply_op2(&b.contiguous()?, CatChannels)
}
