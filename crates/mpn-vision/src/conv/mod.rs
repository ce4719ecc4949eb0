//! Fast 2-D convolution for candle's CPU backend: im2col + matmul, as candle custom ops.
//!
//! candle 0.11's CPU `conv2d` — and even more its backward pass, which goes through
//! `conv_transpose2d` and a transposed `conv2d` — runs far below the speed of its matmul.
//! [`conv2d_sum`] computes `[relu](Σ_i conv2d(x_i, w_i) + bias)` for one or two inputs that
//! land on the same output grid as a single candle custom op ([`CustomOp2`] / [`CustomOp3`])
//! on the inputs and one stacked weight `W = [W_1 | W_2 | bias]` `(C_out, K + 1)`
//! (`K = Σ C_in,i·k_h,i·k_w,i`; the bias multiplies a row of ones):
//!
//! ```text
//! forward, per chunk of images b ∈ [b0, b0 + bc), chunks in parallel:
//!   cols = [im2col(x_1[chunk]); im2col(x_2[chunk]); 1ᵀ]    (K + 1, bc·N),  N = H_out·W_out
//!   out[b] = [relu](W @ cols[:, b])                        (C_out, N) per image, in place
//! backward, per chunk:
//!   dy'  = [out > 0 ⊙] dy[chunk] as (C_out, bc·N)
//!   dWᵀ += cols @ dy'ᵀ                                     (K + 1, C_out)  (cols recomputed)
//!   dx_i[chunk] = col2im(W_iᵀ @ dy')
//! ```
//!
//! Chunks hold about [`CHUNK_BYTES`] of columns, so the column matrix stays in the core's L2
//! cache, and there are at least two per thread. They run on candle's own CPU thread pool
//! (the one its element-wise ops use, as [`mpn_nn::pool`]), each chunk's products
//! single-threaded through the `gemm` crate, which gives the same sums bit for bit as
//! candle's matmul. The columns are recomputed in the backward pass instead of being
//! stored, so the op keeps no large buffers alive; none of the intermediates enters
//! candle's autograd graph (whose accumulation would add passes over them). The gradients
//! themselves are not differentiable again (first order only).
//!
//! [`conv2d_fused`] (one input, bias, optional ReLU) and [`conv2d`] (candle's signature) are
//! the one-input cases. [`residual_block`] runs a whole residual block — conv1 + ReLU, then
//! conv2 + 1×1 shortcut + biases + ReLU as one stacked matmul — per chunk in one op, keeping
//! `h` for its backward pass when a gradient is tracked; [`residual_block_film`] also
//! applies FiLM inside the op, on each chunk while it is in cache, and
//! [`residual_block_film_stacked`] runs it on a channel stack of a constant front (a camera
//! image) and the input without building the stack; [`residual_trunk`] runs several blocks
//! one after the other in one op, so that candle's backward pass does not zero-fill and add
//! a gradient for every block's output. [`Im2Col`] and
//! [`Col2Im`] are also exposed as differentiable custom ops on the whole batch (each the
//! other's backward pass). Only the CPU device with f32 or f64 runs the custom ops; other
//! devices and dtypes fall back to candle's `conv2d`.
//!
//! Files: `im2col` (geometry and the column kernels), `stretch` (their fast path for
//! same convolutions: a row as one stretch of the plane), `pairs` (their fast path for
//! conv1: three taps from one pass over each input row), `chunk` (batch chunks and the layout
//! changes between matmul results and images; the products are `mpn_nn::gemm`'s), `sum`
//! ([`conv2d_sum`] and its one-input forms), `block` (the block's op), `residual` (its
//! entry points [`residual_block`], [`residual_block_film`],
//! [`residual_block_film_stacked`]), `trunk` ([`residual_trunk`]), `film` (FiLM inside the
//! block op), `cat` ([`cat_channels`]); this one holds the plumbing they share (element
//! types, CPU slices, the dtype dispatch).
//!
//! [`CustomOp2`]: candle_core::CustomOp2
//! [`CustomOp3`]: candle_core::CustomOp3

use candle_core::{CpuStorage, DType, Layout, Tensor, WithDType};

/// Runs `$body` with the type alias `$t` set to the element type of `$dtype` (f32 or f64);
/// any other dtype is an error naming the op `$op`. The one dtype dispatch of every op here.
macro_rules! with_float {
    ($op:expr, $dtype:expr, $t:ident => $body:expr) => {
        match $dtype {
            candle_core::DType::F32 => {
                type $t = f32;
                $body
            }
            candle_core::DType::F64 => {
                type $t = f64;
                $body
            }
            dt => candle_core::bail!("{}: unsupported dtype {:?}", $op, dt),
        }
    };
}

/// candle's `CustomOp2` (without FiLM) and `CustomOp3` (with the FiLM input third) for an
/// op type with inherent `name()`, `cpu_fwd_all(x, w, film)` and
/// `bwd_all(x, w, film, res, dy)`: the block's op and the trunk's.
macro_rules! film_custom_ops {
    ($op:ty) => {
        impl candle_core::CustomOp2 for $op {
            fn name(&self) -> &'static str {
                <$op>::name(self)
            }

            fn cpu_fwd(
                &self,
                s1: &candle_core::CpuStorage,
                l1: &candle_core::Layout,
                s2: &candle_core::CpuStorage,
                l2: &candle_core::Layout,
            ) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
                self.cpu_fwd_all((s1, l1), (s2, l2), None)
            }

            fn bwd(
                &self,
                x: &candle_core::Tensor,
                w: &candle_core::Tensor,
                res: &candle_core::Tensor,
                dy: &candle_core::Tensor,
            ) -> candle_core::Result<(Option<candle_core::Tensor>, Option<candle_core::Tensor>)>
            {
                let (dx, dw, _) = self.bwd_all(x, w, None, res, dy)?;
                Ok((dx, dw))
            }
        }

        impl candle_core::CustomOp3 for $op {
            fn name(&self) -> &'static str {
                <$op>::name(self)
            }

            #[allow(clippy::too_many_arguments)]
            fn cpu_fwd(
                &self,
                s1: &candle_core::CpuStorage,
                l1: &candle_core::Layout,
                s2: &candle_core::CpuStorage,
                l2: &candle_core::Layout,
                s3: &candle_core::CpuStorage,
                l3: &candle_core::Layout,
            ) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
                self.cpu_fwd_all((s1, l1), (s2, l2), Some((s3, l3)))
            }

            #[allow(clippy::type_complexity)]
            fn bwd(
                &self,
                x: &candle_core::Tensor,
                w: &candle_core::Tensor,
                film: &candle_core::Tensor,
                res: &candle_core::Tensor,
                dy: &candle_core::Tensor,
            ) -> candle_core::Result<(
                Option<candle_core::Tensor>,
                Option<candle_core::Tensor>,
                Option<candle_core::Tensor>,
            )> {
                self.bwd_all(x, w, Some(film), res, dy)
            }
        }
    };
}

mod block;
mod cat;
mod chunk;
mod film;
mod im2col;
mod pairs;
mod residual;
mod stretch;
mod sum;
mod trunk;

use mpn_nn::pool;

pub use cat::cat_channels;
pub use chunk::CHUNK_BYTES;
pub use im2col::{Col2Im, Im2Col, Im2ColGeometry};
pub use residual::{
    residual_block, residual_block_film, residual_block_film_stacked, BlockWeights,
};
pub use sum::{conv2d, conv2d_fused, conv2d_sum, ConvInput, ConvOptions};
pub use trunk::{residual_trunk, TrunkBlock};

/// Element types the custom ops support.
trait Float: WithDType + Copy + Send + Sync + std::ops::AddAssign + Default + PartialOrd {}
impl Float for f32 {}
impl Float for f64 {}

/// Whether `t`'s device and dtype run the custom ops (the CPU with f32 or f64); everything
/// else takes candle's own ops.
fn runs_custom_ops(t: &Tensor) -> bool {
    t.device().is_cpu() && matches!(t.dtype(), DType::F32 | DType::F64)
}

/// The contiguous slice of a CPU storage, or an error.
fn contiguous<'a, T: Float>(
    s: &'a CpuStorage,
    l: &Layout,
    op: &str,
) -> candle_core::Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&s.as_slice::<T>()?[a..b]),
        None => candle_core::bail!("{op}: input must be contiguous"),
    }
}

/// The transpose of the matrix `t` as a row-major vector (the backward passes' `Wᵀ`).
fn transposed_vec<T: Float>(t: &Tensor) -> candle_core::Result<Vec<T>> {
    t.detach().t()?.contiguous()?.flatten_all()?.to_vec1()
}

/// Borrows the contiguous CPU slices of several tensors at once.
fn slices_of<'a, T: Float>(
    guards: &'a [(candle_core::StorageRef<'a>, &'a Layout)],
) -> candle_core::Result<Vec<&'a [T]>> {
    guards
        .iter()
        .map(|(st, l)| match &**st {
            candle_core::Storage::Cpu(cs) => contiguous::<T>(cs, l, "mpn-conv2d"),
            _ => candle_core::bail!("mpn-conv2d: CPU tensors only"),
        })
        .collect()
}
