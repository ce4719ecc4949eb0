//! [`Linear`]: candle's linear layer whose bias is added by one custom op, and that op,
//! [`add_bias`].
//!
//! candle's `broadcast_add` of a `(N,)` bias to an `(R, N)` matrix puts a broadcast node in
//! the graph: its backward pass zero-fills an `(R, N)` gradient, adds the output gradient
//! into it, then sums its rows through candle's general strided reduction. For the sentence
//! map (`N = H·W`) that is three passes over a large matrix per step. [`add_bias`] gives the
//! bias its gradient as one row sum of the output gradient instead, in the order candle
//! sums (row 0 first, from zero), so values and gradients are the same bit for bit.

use candle_core::{CpuStorage, CustomOp2, DType, Layout, Module, Shape, Tensor};
use candle_nn::VarBuilder;

/// `y + b` on each row: `y` `(R, N)`, `b` `(N,)`, CPU f32 (see [`add_bias`]).
struct AddBias;

impl CustomOp2 for AddBias {
    fn name(&self) -> &'static str {
        "mpn-add-bias"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let y = crate::cpu::values(s1, l1, self.name())?;
        let b = crate::cpu::values(s2, l2, self.name())?;
        let n = b.len();
        if n == 0 || y.len() % n != 0 {
            candle_core::bail!("mpn-add-bias: {:?} + bias {:?}", l1.shape(), l2.shape())
        }
        let mut out = Vec::with_capacity(y.len());
        for row in y.chunks_exact(n) {
            out.extend(row.iter().zip(b).map(|(v, b)| *v + *b));
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        y: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let dy = y.track_op().then(|| grad.clone());
        let db = if b.track_op() {
            let n = b.elem_count();
            let sum = crate::cpu::with_f32(grad, "mpn-add-bias", |g| {
                let mut sum = vec![0f32; n];
                for row in g.chunks_exact(n.max(1)) {
                    for (s, v) in sum.iter_mut().zip(row) {
                        *s += *v;
                    }
                }
                Ok(sum)
            })?;
            Some(Tensor::from_vec(sum, b.shape(), b.device())?)
        } else {
            None
        };
        Ok((dy, db))
    }
}

/// `y + b` broadcast over the rows of `y` `(R, N)` with `b` `(N,)`: candle's
/// `y.broadcast_add(b)`, the same values and gradients, with one op in the graph (see the
/// module docs) for CPU f32; other shapes, dtypes and devices take candle's.
pub fn add_bias(y: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    let fused = y.device().is_cpu()
        && y.dtype() == DType::F32
        && b.dtype() == DType::F32
        && y.rank() == 2
        && b.dims() == [y.dim(1)?];
    if fused {
        y.contiguous()?.apply_op2(&b.contiguous()?, AddBias)
    } else {
        y.broadcast_add(b)
    }
}

/// candle's linear layer (`candle_nn::linear`: the same weight names, initialisation and
/// values) whose bias is added by [`add_bias`] for 2-D inputs.
#[derive(Debug, Clone)]
pub struct Linear(candle_nn::Linear);

impl Linear {
    /// A `(in_dim → out_dim)` layer with a bias, its `weight` and `bias` under `vb`.
    pub fn new(in_dim: usize, out_dim: usize, vb: VarBuilder<'_>) -> candle_core::Result<Self> {
        Ok(Self(candle_nn::linear(in_dim, out_dim, vb)?))
    }

    /// The `(out_dim, in_dim)` weight.
    pub fn weight(&self) -> &Tensor {
        self.0.weight()
    }

    /// The `(out_dim,)` bias.
    pub fn bias(&self) -> Option<&Tensor> {
        self.0.bias()
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        match (x.rank(), self.0.bias()) {
            // candle's own product for 2-D inputs, `x · Wᵀ`, then the bias.
            (2, Some(b)) => add_bias(&x.matmul(&self.0.weight().t()?)?, b),
            _ => self.0.forward(x),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn bits(t: &Tensor) -> Vec<u32> {
        let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn add_bias_equals_candles_broadcast_add_bit_for_bit() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        for (r, n) in [(1, 1), (3, 7), (32, 9216), (5, 1)] {
            let y = Var::randn(0f32, 3., (r, n), &dev)?;
            let b = Var::randn(0f32, 3., n, &dev)?;
            let ours = add_bias(&y, &b)?;
            let theirs = y.broadcast_add(&b)?;
            assert_eq!(bits(&ours), bits(&theirs), "forward ({r}, {n})");
            let w = Tensor::randn(0f32, 1., (r, n), &dev)?;
            let ga = (&ours * &w)?.sum_all()?.backward()?;
            let gb = (&theirs * &w)?.sum_all()?.backward()?;
            for (name, v) in [("y", &y), ("b", &b)] {
                let (a, t) = (ga.get(v).unwrap(), gb.get(v).unwrap());
                assert_eq!(bits(a), bits(t), "grad of {name} ({r}, {n})");
            }
        }
        // Constant inputs get no gradient; a mismatched bias takes candle's path (its error).
        let y = Var::randn(0f32, 1., (2, 3), &dev)?;
        let g = add_bias(&y, &Tensor::ones(3, DType::F32, &dev)?)?
            .sum_all()?
            .backward()?;
        assert!(g.get(&y).is_some());
        assert!(add_bias(&y, &Tensor::ones(4, DType::F32, &dev)?).is_err());
        Ok(())
    }

    #[test]
    fn linear_equals_candles_linear_bit_for_bit() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        let vm = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let ours = Linear::new(16, 40, vb.pp("l"))?;
        let theirs = candle_nn::Linear::new(
            ours.weight().clone(),
            Some(vm.get(40, "l.bias", candle_nn::Init::Const(0.), DType::F32, &dev)?),
        );
        // The same weight names as candle's `linear`.
        let names: Vec<String> = vm.data().lock().unwrap().keys().cloned().collect();
        assert!(names.contains(&"l.weight".to_string()) && names.contains(&"l.bias".to_string()));
        let x = Var::randn(0f32, 1., (8, 16), &dev)?;
        let (a, t) = (ours.forward(&x)?, theirs.forward(&x)?);
        assert_eq!(bits(&a), bits(&t));
        let ga = a.sum_all()?.backward()?;
        let gt = t.sum_all()?.backward()?;
        assert_eq!(bits(ga.get(&x).unwrap()), bits(gt.get(&x).unwrap()));
        // 3-D inputs take candle's own forward.
        let x3 = Tensor::randn(0f32, 1., (2, 8, 16), &dev)?;
        assert_eq!(bits(&ours.forward(&x3)?), bits(&theirs.forward(&x3)?));
        Ok(())
    }
}
