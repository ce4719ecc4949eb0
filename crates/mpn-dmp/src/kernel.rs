//! The operator product as a candle custom op on the CPU.
//!
//! Plain tensor ops would compute `inputs @ op` as (B·D, T), transpose it to (B, T, D) with
//! an element-by-element strided copy, and in the backward pass also compute the gradient
//! of the constant operator (a second matmul as large as the forward one). This op instead
//! multiplies `opᵀ @ inputsᵀ` into (T, B·D), whose layout is (T, B, D), permutes it to
//! (B, T, D) with D-element block copies, and its backward returns only the gradient of the
//! inputs. All arithmetic is candle's own matmul and strided copy.

use candle_core::backend::BackendStorage;
use candle_core::{bail, CpuStorage, CustomOp1, Layout, Result, Shape, Storage, Tensor};

/// `inputs` (B·D, K+2) ↦ positions (B, T, D) for a fixed operator.
pub(crate) struct ApplyOperator {
    /// The transposed operator (T, K + 2), contiguous, on the CPU.
    pub op_t: Tensor,
    /// Batch size B.
    pub batch: usize,
    /// DOFs D.
    pub dofs: usize,
}

impl ApplyOperator {
    fn steps(&self) -> usize {
        self.op_t.dims()[0]
    }
}

impl CustomOp1 for ApplyOperator {
    fn name(&self) -> &'static str {
        "dmp-apply-operator"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (t, bd, kp) = (self.steps(), self.batch * self.dofs, self.op_t.dims()[1]);
        if layout.dims() != [bd, kp] {
            bail!(
                "dmp-apply-operator: inputs {:?}, expected ({bd}, {kp})",
                layout.dims()
            );
        }
        let (op_storage, op_layout) = self.op_t.storage_and_layout();
        let Storage::Cpu(op) = &*op_storage else {
            bail!("dmp-apply-operator: operator is not on the CPU")
        };
        // (T, K') @ (K', B·D): the inputs, transposed as a view.
        let y_tbd = op.matmul(storage, (1, t, bd, kp), op_layout, &layout.transpose(0, 1)?)?;
        // (T, B, D) -> (B, T, D).
        let src = Layout::contiguous((t, self.batch, self.dofs)).transpose(0, 1)?;
        let mut out = match &y_tbd {
            CpuStorage::F32(_) => CpuStorage::F32(vec![0.0; t * bd]),
            CpuStorage::F64(_) => CpuStorage::F64(vec![0.0; t * bd]),
            _ => bail!("dmp-apply-operator: only f32 and f64 are supported"),
        };
        y_tbd.copy_strided_src(&mut out, 0, &src)?;
        Ok((out, Shape::from((self.batch, t, self.dofs))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let (t, bd) = (self.steps(), self.batch * self.dofs);
        // (B, T, D) -> (T, B·D), then (B·D, T) @ (T, K') as a transposed view.
        let g_tbd = grad.transpose(0, 1)?.contiguous()?.reshape((t, bd))?;
        Ok(Some(g_tbd.t()?.matmul(&self.op_t)?))
    }
}
