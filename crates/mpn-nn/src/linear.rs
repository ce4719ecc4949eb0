//! [`linear`] (`x · Wᵀ + b` as one custom op) and [`Linear`] (candle's linear layer on it).
//!
//! candle's `x.matmul(&w.t())` puts a transpose node in the graph: its backward pass adds the
//! weight's gradient, computed transposed, into a zero-filled `(out, in)` gradient through
//! candle's strided element-wise path, one element at a time; for the sentence map (`out =
//! H·W`) that pass costs more than the products. [`linear`]'s op computes `x · Wᵀ + b` and,
//! backward, `dx = dy · W`, `dW = dyᵀ · x` (written in `W`'s layout) and `db`, its products in
//! pieces on the threads of [`crate::pool`] for the large layers (the sentence map, the
//! n-gram banks) — the same values and gradients as candle's, bit for bit (unit tests
//! against `candle_nn::Linear` and candle's ops).
//!
//! candle's `broadcast_add` of the bias would add a broadcast node, whose backward pass
//! zero-fills an `(R, N)` gradient, adds the output gradient into it and sums its rows
//! through candle's general strided reduction; the op sums the rows once, in the order
//! candle sums (row 0 first, from zero).

use candle_core::{CpuStorage, CustomOp3, DType, Layout, Module, Shape, Tensor};
use candle_nn::VarBuilder;

use crate::gemm::{matmul, Mat};

/// Below this many multiply–adds a layer runs on the calling thread alone (handing pieces
/// to the pool costs more than it saves).
const PARALLEL_MACS: usize = 1 << 22;

/// The sum of the rows of the `(·, n)` matrix `g`, row 0 first from zero: the order of
/// candle's reduction of a broadcast bias's gradient.
fn row_sum(g: &[f32], n: usize) -> Vec<f32> {
    let mut sum = vec![0f32; n];
    for row in g.chunks_exact(n.max(1)) {
        for (s, v) in sum.iter_mut().zip(row) {
            *s += *v;
        }
    }
    sum
}

/// `x · Wᵀ + b` on `(x, W, b)`: `x` `(R, I)`, `W` `(O, I)`, `b` `(O,)`, CPU f32 (see
/// [`linear`]).
struct LinearOp;

/// Splits `0..n` into `parts` ranges of near-equal length (fewer when `n` is smaller, none
/// for no parts).
fn ranges(n: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    if parts == 0 {
        return Vec::new();
    }
    let step = n.div_ceil(parts).max(1);
    (0..n).step_by(step).map(|a| a..(a + step).min(n)).collect()
}

/// One piece of the backward pass: rows of `dx` or rows of `dW`.
enum Piece {
    Dx(std::ops::Range<usize>),
    Dw(std::ops::Range<usize>),
}

impl LinearOp {
    const NAME: &'static str = "mpn-linear";

    /// `(R, I, O)` of the operands, or an error naming the shapes.
    fn dims(x: &Shape, w: &Shape, b: &Shape) -> candle_core::Result<(usize, usize, usize)> {
        match (x.dims(), w.dims(), b.dims()) {
            (&[r, i], &[o, i2], &[o2]) if i == i2 && o == o2 => Ok((r, i, o)),
            _ => candle_core::bail!("{}: x {x:?}, weight {w:?}, bias {b:?}", Self::NAME),
        }
    }

    /// Pieces per product: one unless the layer is large enough for the pool.
    fn parts(r: usize, i: usize, o: usize) -> usize {
        if r * i * o < PARALLEL_MACS {
            1
        } else {
            crate::pool::threads()
        }
    }
}

impl CustomOp3 for LinearOp {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (r, i, o) = Self::dims(l1.shape(), l2.shape(), l3.shape())?;
        let x = crate::cpu::values(s1, l1, Self::NAME)?;
        let w = crate::cpu::values(s2, l2, Self::NAME)?;
        let b = crate::cpu::values(s3, l3, Self::NAME)?;
        // candle's product `x · Wᵀ` (the same strides, so the same sums) in pieces along the
        // longer side: rows of `x`, or output columns, so that each thread packs only its
        // rows of `W` for `gemm`.
        let parts = Self::parts(r, i, o);
        let y = if r >= o {
            let pieces = crate::pool::map(ranges(r, parts), |_, rows| {
                let xp = Mat::rows(&x[rows.start * i..rows.end * i], rows.len(), i, i);
                matmul(xp, Mat::rows(w, o, i, i).t())
            })?;
            let mut y: Vec<f32> = pieces.concat();
            for row in y.chunks_exact_mut(o.max(1)) {
                row.iter_mut().zip(b).for_each(|(v, b)| *v += *b);
            }
            y
        } else {
            let pieces = crate::pool::map(ranges(o, parts), |_, cols| {
                let wp = Mat::rows(&w[cols.start * i..cols.end * i], cols.len(), i, i);
                Ok((cols.clone(), matmul(Mat::rows(x, r, i, i), wp.t())?))
            })?;
            // The pieces' rows side by side, plus the bias.
            let mut y = Vec::with_capacity(r * o);
            for row in 0..r {
                for (cols, part) in &pieces {
                    let vals = &part[row * cols.len()..(row + 1) * cols.len()];
                    y.extend(vals.iter().zip(&b[cols.clone()]).map(|(v, b)| *v + *b));
                }
            }
            y
        };
        Ok((CpuStorage::F32(y), Shape::from((r, o))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        dy: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (r, i, o) = Self::dims(x.shape(), w.shape(), b.shape())?;
        let (want_x, want_w) = (x.track_op(), w.track_op());
        let dev = x.device();
        // dx = dy · W (candle's `dy · (Wᵀ)ᵀ`) in pieces of rows, dW = dyᵀ · x (candle's
        // `(xᵀ · dy)ᵀ`, written in W's layout) in pieces of rows of W: the same sums.
        let parts = Self::parts(r, i, o);
        let (px, pw) = match (want_x, want_w) {
            (true, true) => (parts.div_ceil(2), (parts / 2).max(1)),
            (true, false) => (parts, 0),
            (false, true) => (0, parts),
            (false, false) => (0, 0),
        };
        let mut pieces: Vec<Piece> = ranges(r, px).into_iter().map(Piece::Dx).collect();
        let n_dx = pieces.len();
        pieces.extend(ranges(o, pw).into_iter().map(Piece::Dw));
        crate::cpu::with_f32(dy, Self::NAME, |g| {
            crate::cpu::with_f32(x, Self::NAME, |xv| {
                crate::cpu::with_f32(w, Self::NAME, |wv| {
                    let mut dx = crate::pool::map(pieces, |_, piece| match piece {
                        Piece::Dx(rows) => {
                            let gp = Mat::rows(&g[rows.start * o..rows.end * o], rows.len(), o, o);
                            matmul(gp, Mat::rows(wv, o, i, i))
                        }
                        Piece::Dw(rows) => {
                            let gt = Mat::rows(&g[rows.start..], r, rows.len(), o).t();
                            matmul(gt, Mat::rows(xv, r, i, i))
                        }
                    })?;
                    // The pieces come back in order, dx's first; one piece is moved, not
                    // copied.
                    let dw = dx.split_off(n_dx);
                    let gather = |mut parts: Vec<Vec<f32>>, shape: (usize, usize)| {
                        let v = match parts.len() {
                            0 => return Ok(None),
                            1 => parts.pop().unwrap_or_default(),
                            _ => parts.concat(),
                        };
                        Tensor::from_vec(v, shape, dev).map(Some)
                    };
                    let db = b
                        .track_op()
                        .then(|| Tensor::from_vec(row_sum(g, o), o, dev))
                        .transpose()?;
                    Ok((gather(dx, (r, i))?, gather(dw, (o, i))?, db))
                })
            })
        })
    }
}

/// `x · Wᵀ + b` for `x` `(R, I)`, `w` `(O, I)`, `b` `(O,)`: candle's `x.matmul(&w.t())`
/// followed by a broadcast add of `b`, with the same values and gradients, as one op for
/// f32 on the CPU (see the module docs); other dtypes and devices take candle's ops.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    let fused = x.device().is_cpu()
        && [x.dtype(), w.dtype(), b.dtype()] == [DType::F32; 3]
        && x.rank() == 2;
    if fused {
        x.contiguous()?
            .apply_op3(&w.contiguous()?, &b.contiguous()?, LinearOp)
    } else {
        x.matmul(&w.t()?)?.broadcast_add(b)
    }
}

/// candle's linear layer (`candle_nn::linear`: the same weight names, initialisation,
/// values and gradients), as one op for 2-D f32 inputs on the CPU (see the module docs).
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
            (2, Some(b)) => linear(x, self.0.weight(), b),
            _ => self.0.forward(x),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SeededNormal;
    use candle_core::Device;

    use crate::cpu::bits;

    #[test]
    fn linear_equals_candles_linear_bit_for_bit() -> candle_core::Result<()> {
        let mut normal = SeededNormal::new(2);
        let dev = Device::Cpu;
        // Small layers (one thread) and the network's large ones (the sentence map, the
        // heads at the outlier-exposure batch): values and all three gradients.
        for (r, i, o) in [
            (8, 16, 40),
            (1, 3, 1),
            (32, 32, 9216),
            (48, 256, 256),
            (33, 256, 175),
        ] {
            let vm = candle_nn::VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            let ours = Linear::new(i, o, vb.pp("l"))?;
            let bias = vm.get(o, "l.bias", candle_nn::Init::Const(0.), DType::F32, &dev)?;
            crate::seed_init(&vm, 2)?;
            let theirs = candle_nn::Linear::new(ours.weight().clone(), Some(bias.clone()));
            // The same weight names as candle's `linear`.
            let names: Vec<String> = vm.data().lock().unwrap().keys().cloned().collect();
            assert!(names.contains(&"l.weight".into()) && names.contains(&"l.bias".into()));
            let x = normal.var(0f32, 1., (r, i), &dev)?;
            let (a, t) = (ours.forward(&x)?, theirs.forward(&x)?);
            assert_eq!(bits(&a), bits(&t), "forward ({r}, {i} → {o})");
            let m = normal.randn(0f32, 1., (r, o), &dev)?;
            let ga = (&a * &m)?.sum_all()?.backward()?;
            let gt = (&t * &m)?.sum_all()?.backward()?;
            for (name, v) in [
                ("x", x.as_tensor()),
                ("weight", ours.weight()),
                ("bias", &bias),
            ] {
                let (ga, gt) = (ga.get(v).unwrap(), gt.get(v).unwrap());
                assert_eq!(bits(ga), bits(gt), "grad of {name} ({r}, {i} → {o})");
            }
            // 3-D inputs take candle's own forward.
            let x3 = normal.randn(0f32, 1., (2, r, i), &dev)?;
            assert_eq!(bits(&ours.forward(&x3)?), bits(&theirs.forward(&x3)?));
        }
        // A constant input (the n-gram banks' windows: many rows, a long reduction for
        // dW, split over the threads by rows of W) gets no gradient; the weights get
        // candle's.
        for (r, i, o) in [(1024, 248, 32), (993, 62, 32)] {
            let w = normal.var(0f32, 0.1, (o, i), &dev)?;
            let b = normal.var(0f32, 0.1, o, &dev)?;
            let x = normal.randn(0f32, 1., (r, i), &dev)?;
            let theirs = x.matmul(&w.t()?)?.broadcast_add(&b)?;
            let (a, t) = (linear(&x, &w, &b)?, theirs);
            assert_eq!(bits(&a), bits(&t), "forward ({r}, {i} → {o})");
            let m = normal.randn(0f32, 1., (r, o), &dev)?;
            let ga = (&a * &m)?.sum_all()?.backward()?;
            let gt = (&t * &m)?.sum_all()?.backward()?;
            assert!(ga.get(&x).is_none());
            for (name, v) in [("weight", w.as_tensor()), ("bias", b.as_tensor())] {
                let (ga, gt) = (ga.get(v).unwrap(), gt.get(v).unwrap());
                assert_eq!(bits(ga), bits(gt), "grad of {name} ({r}, {i} → {o})");
            }
        }
        // Mismatched shapes are errors naming the op and the shapes; an empty batch is an
        // empty result.
        let (x, w, b) = (
            Tensor::zeros((2, 4), DType::F32, &dev)?,
            Tensor::zeros((3, 5), DType::F32, &dev)?,
            Tensor::zeros(3, DType::F32, &dev)?,
        );
        let e = linear(&x, &w, &b).unwrap_err().to_string();
        assert!(e.contains("mpn-linear") && e.contains("[3, 5]"), "{e}");
        let empty = linear(&Tensor::zeros((0, 5), DType::F32, &dev)?, &w, &b)?;
        assert_eq!(empty.dims(), [0, 3]);
        // A constant input gets no gradient, the weights still do.
        let vm = candle_nn::VarMap::new();
        let l = Linear::new(4, 3, VarBuilder::from_varmap(&vm, DType::F32, &dev).pp("l"))?;
        crate::seed_init(&vm, 3)?;
        let x = normal.randn(0f32, 1., (2, 4), &dev)?;
        let g = l.forward(&x)?.sum_all()?.backward()?;
        assert!(g.get(&x).is_none() && g.get(l.weight()).is_some());
        Ok(())
    }
}
