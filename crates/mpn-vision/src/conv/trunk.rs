//! [`residual_trunk`]: several residual blocks in a row as one custom op.
//!
//! Chained as separate ops, each block's output is a node of candle's graph, and candle's
//! backward pass gives it a zero-filled gradient to which it adds the next block's input
//! gradient: two passes over the largest activations of the network that compute nothing.
//! The trunk runs the same [`BlockOp`]s one after the other on its own buffers, so only its
//! input, its output, the weights and the FiLM inputs meet candle's graph.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, Layout, Shape, Tensor, WithDType};

use super::block::{BlockOp, Wanted};
use super::residual::{
    check_front, checked, prepared, reads_in_place, residual_block_film,
    residual_block_film_stacked,
};
use super::{contiguous, runs_custom_ops, BlockWeights, Float};

/// One block of a [`residual_trunk`]: its weights and, under FiLM, its `(B, 2C)` rows
/// `[γ | β]`.
#[derive(Debug, Clone, Copy)]
pub struct TrunkBlock<'a> {
    /// The block's weights.
    pub weights: BlockWeights<'a>,
    /// Its FiLM input, if it has one.
    pub film: Option<&'a Tensor>,
}

/// The blocks one after the other: the first on `[front ⧺ x]` (on `x` alone without a
/// front), each later one on the output of the one before, each as
/// [`residual_block_film_stacked`] / [`super::residual_block_film`] computes it — the same
/// values and gradients (up to the sign of zeros, which candle's accumulation between the
/// separate ops turns positive).
///
/// On the CPU with f32/f64, with every block under FiLM or none, this is one custom op on
/// `(x, flat weights of all blocks, flat FiLM inputs of all blocks)`; otherwise (another
/// device, a tracked `front`, FiLM on some blocks only) it is the chain of blocks.
pub fn residual_trunk(
    front: Option<&Tensor>,
    x: &Tensor,
    blocks: &[TrunkBlock<'_>],
) -> candle_core::Result<Tensor> {
    let filmed = blocks.iter().filter(|b| b.film.is_some()).count();
    let fused = runs_custom_ops(x)
        && !blocks.is_empty()
        && (filmed == 0 || filmed == blocks.len())
        && front.is_none_or(|f| reads_in_place(f, x));
    if !fused {
        return chain(front, x, blocks);
    }
    if let Some(f) = front {
        check_front("residual_trunk", f, x)?;
    }
    let (b, c_x, mut h, mut w) = x.dims4()?;
    let mut c_in = c_x + front.map_or(Ok(0), |f| f.dim(1))?;
    let (mut ops, mut flats, mut films) = (Vec::new(), Vec::new(), Vec::new());
    for (i, block) in blocks.iter().enumerate() {
        let geometry = checked((b, c_in, h, w), block.weights, block.film)?;
        let (op, flat) = prepared(front.filter(|_| i == 0), geometry, block.weights)?;
        (c_in, h, w) = (op.c, op.g1.out_h(), op.g1.out_w());
        ops.push(op);
        flats.push(flat);
        if let Some(f) = block.film {
            films.push(f.contiguous()?.flatten_all()?);
        }
    }
    let flat = Tensor::cat(&flats, 0)?;
    let film = (!films.is_empty())
        .then(|| Tensor::cat(&films, 0))
        .transpose()?;
    let keep = x.track_op() || flat.track_op() || film.as_ref().is_some_and(Tensor::track_op);
    for op in &mut ops {
        op.keep = keep;
    }
    let op = TrunkOp {
        blocks: ops,
        keep,
        outputs: std::sync::Mutex::new(None),
    };
    match film {
        Some(f) => x.contiguous()?.apply_op3(&flat, &f, op),
        None => x.contiguous()?.apply_op2(&flat, op),
    }
}

/// The trunk as separate block ops.
fn chain(
    front: Option<&Tensor>,
    x: &Tensor,
    blocks: &[TrunkBlock<'_>],
) -> candle_core::Result<Tensor> {
    let mut x = x.clone();
    for (i, block) in blocks.iter().enumerate() {
        x = match front.filter(|_| i == 0) {
            Some(f) => residual_block_film_stacked(f, &x, block.weights, block.film)?,
            None => residual_block_film(&x, block.weights, block.film)?,
        };
    }
    Ok(x)
}

/// The trunk as one custom op on `(x, flat weights)`, or under FiLM on `(x, flat weights,
/// film)` with `film` every block's `(B, 2C)` FiLM rows, flattened and concatenated.
#[derive(Debug)]
struct TrunkOp {
    blocks: Vec<BlockOp>,
    /// Whether a gradient will be asked for: only then are the blocks' outputs kept.
    keep: bool,
    /// The output of every block but the last (the next one's input), from the forward
    /// pass, for the backward pass.
    outputs: std::sync::Mutex<Option<Vec<Tensor>>>,
}

impl TrunkOp {
    fn name(&self) -> &'static str {
        "mpn-residual-trunk"
    }

    /// `(start, len)` of block `i`'s flat weights and of its flat FiLM input for `b` images.
    fn spans(&self, i: usize, b: usize) -> ((usize, usize), (usize, usize)) {
        let weights = BlockOp::weights_len;
        let films = |op: &BlockOp| b * 2 * op.c;
        let w0 = self.blocks[..i].iter().map(weights).sum();
        let f0 = self.blocks[..i].iter().map(films).sum();
        let op = &self.blocks[i];
        ((w0, weights(op)), (f0, films(op)))
    }

    fn fwd<T: Float>(
        &self,
        x: &[T],
        b: usize,
        w: &[T],
        film: Option<&[T]>,
    ) -> candle_core::Result<Vec<T>> {
        let mut outputs: Vec<Vec<T>> = Vec::with_capacity(self.blocks.len());
        for (i, op) in self.blocks.iter().enumerate() {
            let ((w0, wn), (f0, fn_)) = self.spans(i, b);
            let (w, film) = (&w[w0..w0 + wn], film.map(|f| &f[f0..f0 + fn_]));
            let out = match i {
                0 => op.with_front(|front| op.fwd((front, x), b, w, film))?,
                _ => op.fwd((None, &outputs[i - 1][..]), b, w, film)?,
            };
            if !self.keep && i > 0 {
                outputs[i - 1] = Vec::new();
            }
            outputs.push(out);
        }
        let last = outputs.pop().unwrap_or_default();
        if self.keep {
            let dev = candle_core::Device::Cpu;
            let kept = outputs
                .into_iter()
                .enumerate()
                .map(|(i, o)| Tensor::from_vec(o, self.blocks[i].out_shape(b), &dev))
                .collect::<candle_core::Result<Vec<_>>>()?;
            if let Ok(mut slot) = self.outputs.lock() {
                *slot = Some(kept);
            }
        }
        Ok(last)
    }

    fn cpu_fwd_all(
        &self,
        (s1, l1): (&CpuStorage, &Layout),
        (s2, l2): (&CpuStorage, &Layout),
        film: Option<(&CpuStorage, &Layout)>,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        // Never empty: `residual_trunk` builds the op from at least one block.
        let (first, last) = (&self.blocks[0], &self.blocks[self.blocks.len() - 1]);
        let b = first.batch(l1.shape())?;
        let name = self.name();
        let out = with_float!(name, s1.dtype(), T => {
            let x = contiguous::<T>(s1, l1, name)?;
            let w = contiguous::<T>(s2, l2, name)?;
            let f = film.map(|(s, l)| contiguous::<T>(s, l, name)).transpose()?;
            T::to_cpu_storage_owned(self.fwd(x, b, w, f)?)
        });
        Ok((out, last.out_shape(b)))
    }

    /// The blocks' backward passes from the last to the first, each one's input gradient
    /// the output gradient of the one before.
    fn bwd_all(
        &self,
        x: &Tensor,
        w: &Tensor,
        film: Option<&Tensor>,
        res: &Tensor,
        dy: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let tracked = Wanted::tracked(x, w, film);
        if tracked.none() {
            return Ok((None, None, None));
        }
        let outputs = self
            .outputs
            .lock()
            .ok()
            .and_then(|k| k.clone())
            .ok_or_else(|| candle_core::Error::Msg(format!("{}: no forward state", self.name())))?;
        let b = x.dim(0)?;
        let n = self.blocks.len();
        let dev = candle_core::Device::Cpu;
        let (mut dws, mut dfs) = (vec![None; n], vec![None; n]);
        let mut dy = dy.clone();
        let mut dx = None;
        for (i, op) in self.blocks.iter().enumerate().rev() {
            let input = if i == 0 { x } else { &outputs[i - 1] };
            let output = if i + 1 == n { res } else { &outputs[i] };
            let (h, y) = op.state(film.is_some(), output)?;
            let ((w0, wn), (f0, fn_)) = self.spans(i, b);
            let w_i = w.narrow(0, w0, wn)?;
            let film_i = film
                .map(|f| f.narrow(0, f0, fn_)?.reshape((b, 2 * op.c)))
                .transpose()?;
            // Every block but the first passes its input gradient on.
            let want = Wanted {
                x: i > 0 || tracked.x,
                ..tracked
            };
            with_float!(self.name(), dy.dtype(), T => {
                let (d, dw, df) = op.bwd_cpu::<T>(input, &h, &w_i, film_i.as_ref(), &y, &dy, want)?;
                (dws[i], dfs[i]) = (dw, df);
                if want.x {
                    let d = Tensor::from_vec(d, input.shape(), &dev)?;
                    match i {
                        0 => dx = Some(d),
                        _ => dy = d,
                    }
                }
            });
        }
        let flat = |parts: Vec<Option<Tensor>>| -> candle_core::Result<Option<Tensor>> {
            let parts: Option<Vec<Tensor>> = parts.into_iter().collect();
            parts
                .map(|p| {
                    let p = p
                        .iter()
                        .map(Tensor::flatten_all)
                        .collect::<candle_core::Result<Vec<_>>>()?;
                    Tensor::cat(&p, 0)
                })
                .transpose()
        };
        let dw = if tracked.w { flat(dws)? } else { None };
        let df = if tracked.film { flat(dfs)? } else { None };
        Ok((dx, dw, df))
    }
}

film_custom_ops!(TrunkOp);
