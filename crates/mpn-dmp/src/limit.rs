//! The matrix products of the fused rollout + MSE alone: the GEMM limit it is measured
//! against.

use candle_core::{bail, DType, Result, Storage, Tensor, WithDType};

use crate::block;
use crate::schedule;
use crate::DmpConfig;

/// Runs the forward and backward products of [`crate::Dmp::rollout_mse`] for a batch of
/// `batch` on zero inputs, with the position operator `op` = (A (K + 2, T), Aᵀ): per block,
/// exactly as the fused op calls them (same routine, shapes, layouts and threads), or with
/// `whole` as one call each over the whole batch.
pub(crate) fn gemms(
    op: (&Tensor, &Tensor),
    batch: usize,
    cfg: &DmpConfig,
    whole: bool,
) -> Result<()> {
    match op.0.dtype() {
        DType::F32 => gemms_in::<f32>(op, batch, cfg, whole),
        DType::F64 => gemms_in::<f64>(op, batch, cfg, whole),
        dt => bail!("dmp-rollout-mse: unsupported dtype {dt:?}"),
    }
}

fn gemms_in<T: WithDType>(
    (op, op_t): (&Tensor, &Tensor),
    batch: usize,
    cfg: &DmpConfig,
    whole: bool,
) -> Result<()> {
    let (t, dofs, kp) = (cfg.steps, cfg.dofs, cfg.basis + 2);
    let (op_s, _) = op.storage_and_layout();
    let (op_t_s, _) = op_t.storage_and_layout();
    let (Storage::Cpu(op), Storage::Cpu(op_t)) = (&*op_s, &*op_t_s) else {
        bail!("dmp-rollout-mse: the GEMM limit is measured on the CPU only")
    };
    let inputs = T::to_cpu_storage_owned(vec![T::zero(); batch * dofs * kp]);
    let pair = |b0: usize, nb: usize| -> Result<()> {
        let n = nb * dofs;
        let pred = block::forward_product(op_t, &inputs, b0 * dofs * kp, t, n, kp)?;
        block::backward_product(op, &pred, t, n, kp).map(|_| ())
    };
    if whole {
        return pair(0, batch);
    }
    let nb = schedule::block_batches(t, dofs, batch);
    schedule::for_each_block(batch.div_ceil(nb), |i| {
        let b0 = i * nb;
        pair(b0, nb.min(batch - b0))
    })
}
