//! A fused, weighted trajectory MSE: the loss imitation learning puts behind a rollout.
//!
//! Written with plain tensor ops, `((y − target)² · w).mean()` allocates four (B, T, D)
//! temporaries forward, and its backward computes a gradient for the (constant) target as
//! well. The fused op reduces in one pass and its backward writes one tensor: the gradient
//! of the prediction only.

use candle_core::backend::BackendStorage;
use candle_core::{bail, CpuStorage, CustomOp2, DType, Layout, Shape, Tensor};

use crate::{DmpError, Result};

/// Mean over all elements of `w_d · (pred − target)²`, for (…, D) tensors with per-DOF
/// weights `w` (length D; `None` = all ones). Differentiable with respect to `pred`;
/// `target` is treated as a constant. Returns a scalar (rank-0) tensor.
pub fn trajectory_mse(
    pred: &Tensor,
    target: &Tensor,
    dof_weights: Option<&[f64]>,
) -> Result<Tensor> {
    if pred.dims() != target.dims() {
        return Err(DmpError::Shape {
            what: "target",
            expected: format!("the prediction's shape {:?}", pred.dims()),
            got: target.dims().to_vec(),
        });
    }
    let d = pred.dims().last().copied().unwrap_or(1);
    let weights = dof_weights_or_ones(dof_weights, d)?;
    if pred.elem_count() == 0 {
        return Err(DmpError::Shape {
            what: "pred",
            expected: "at least one element".into(),
            got: pred.dims().to_vec(),
        });
    }
    if !pred.device().is_cpu() {
        let w = Tensor::from_slice(&weights, d, pred.device())?.to_dtype(pred.dtype())?;
        return Ok((pred - target)?.sqr()?.broadcast_mul(&w)?.mean_all()?);
    }
    let target = target.detach().to_dtype(pred.dtype())?;
    Ok(pred
        .contiguous()?
        .apply_op2(&target.contiguous()?, WeightedMse { weights })?)
}

struct WeightedMse {
    weights: Vec<f64>,
}

fn slices<'a, T: candle_core::WithDType>(
    a: &'a CpuStorage,
    la: &Layout,
    b: &'a CpuStorage,
    lb: &Layout,
) -> candle_core::Result<(&'a [T], &'a [T])> {
    let (Some((a0, a1)), Some((b0, b1))) = (la.contiguous_offsets(), lb.contiguous_offsets())
    else {
        bail!("weighted-mse: inputs must be contiguous")
    };
    Ok((&a.as_slice::<T>()?[a0..a1], &b.as_slice::<T>()?[b0..b1]))
}

impl WeightedMse {
    fn sum<T: candle_core::WithDType>(&self, p: &[T], t: &[T]) -> f64 {
        let d = self.weights.len();
        let mut acc = vec![0.0f64; d];
        for (pr, tr) in p.chunks_exact(d).zip(t.chunks_exact(d)) {
            for (a, (&x, &y)) in acc.iter_mut().zip(pr.iter().zip(tr)) {
                let e = x.to_f64() - y.to_f64();
                *a += e * e;
            }
        }
        acc.iter()
            .zip(&self.weights)
            .map(|(a, w)| a * w)
            .sum::<f64>()
            / p.len() as f64
    }
}

impl CustomOp2 for WeightedMse {
    fn name(&self) -> &'static str {
        "weighted-mse"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let out = match s1.dtype() {
            DType::F32 => {
                let (p, t) = slices::<f32>(s1, l1, s2, l2)?;
                CpuStorage::F32(vec![self.sum(p, t) as f32])
            }
            DType::F64 => {
                let (p, t) = slices::<f64>(s1, l1, s2, l2)?;
                CpuStorage::F64(vec![self.sum(p, t)])
            }
            dt => bail!("weighted-mse: unsupported dtype {dt:?}"),
        };
        Ok((out, Shape::from(())))
    }

    fn bwd(
        &self,
        pred: &Tensor,
        target: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        // d/dp = 2 w_d (p − t) / N · grad, written in one pass.
        let scale = 2.0 * grad.to_dtype(DType::F64)?.to_scalar::<f64>()? / pred.elem_count() as f64;
        let g = pred.apply_op2_no_bwd(
            target,
            &MseGrad {
                weights: self.weights.iter().map(|w| w * scale).collect(),
            },
        )?;
        Ok((Some(g), None))
    }
}

struct MseGrad {
    weights: Vec<f64>,
}

impl CustomOp2 for MseGrad {
    fn name(&self) -> &'static str {
        "weighted-mse-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        /// `w_d (p − t)` in the tensor's own dtype: as fast as a copy.
        fn grad<T: candle_core::WithDType>(p: &[T], t: &[T], w: &[f64]) -> Vec<T> {
            let w: Vec<T> = w.iter().map(|&v| T::from_f64(v)).collect();
            let mut out = Vec::with_capacity(p.len());
            for (pr, tr) in p.chunks_exact(w.len()).zip(t.chunks_exact(w.len())) {
                for ((&x, &y), &wd) in pr.iter().zip(tr).zip(&w) {
                    out.push(wd * (x - y));
                }
            }
            out
        }
        let out = match s1.dtype() {
            DType::F32 => {
                let (p, t) = slices::<f32>(s1, l1, s2, l2)?;
                CpuStorage::F32(grad(p, t, &self.weights))
            }
            DType::F64 => {
                let (p, t) = slices::<f64>(s1, l1, s2, l2)?;
                CpuStorage::F64(grad(p, t, &self.weights))
            }
            dt => bail!("weighted-mse-grad: unsupported dtype {dt:?}"),
        };
        Ok((out, l1.shape().clone()))
    }
}

/// The per-DOF loss weights: `dof_weights` checked to hold one weight per DOF, or all ones.
pub(crate) fn dof_weights_or_ones(dof_weights: Option<&[f64]>, d: usize) -> Result<Vec<f64>> {
    match dof_weights {
        Some(w) if w.len() != d => Err(DmpError::Shape {
            what: "dof_weights",
            expected: format!("one weight per DOF ({d})"),
            got: vec![w.len()],
        }),
        Some(w) => Ok(w.to_vec()),
        None => Ok(vec![1.0; d]),
    }
}
