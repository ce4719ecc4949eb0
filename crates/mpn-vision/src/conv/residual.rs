//! The residual block's entry points: [`residual_block`], [`residual_block_film`],
//! [`residual_block_film_stacked`] (one [`BlockOp`] each), and the checks and weight
//! layout they share with [`super::residual_trunk`].

use candle_core::Tensor;

use super::block::BlockOp;
use super::cat::cat_channels;
use super::film::film_candle;
use super::im2col::Im2ColGeometry;
use super::runs_custom_ops;
use super::sum::{conv2d_fused, conv2d_sum, ConvInput, ConvOptions};

/// The weights of one residual block (candle conv layout).
#[derive(Debug, Clone, Copy)]
pub struct BlockWeights<'a> {
    /// conv1 (3×3, stride 2, padding 1): `(C, C_in, 3, 3)`.
    pub w1: &'a Tensor,
    /// conv1 bias `(C,)`.
    pub b1: &'a Tensor,
    /// conv2 (3×3, stride 1, padding 1): `(C, C, 3, 3)`.
    pub w2: &'a Tensor,
    /// conv2 bias `(C,)`.
    pub b2: &'a Tensor,
    /// shortcut (1×1, stride 2): `(C, C_in, 1, 1)`.
    pub ws: &'a Tensor,
    /// shortcut bias `(C,)`.
    pub bs: &'a Tensor,
}

/// The residual block `relu(conv2(h) + b2 + shortcut(x) + bs)` with
/// `h = relu(conv1(x) + b1)`: `x` `(B, C_in, H, W)` → `(B, C, ⌈H/2⌉, ⌈W/2⌉)`.
///
/// On the CPU with f32/f64 this is one custom op: per chunk of images, conv1's matmul, the
/// ReLU, and one matmul for conv2 + shortcut + biases, with `h` kept for the backward pass
/// when any input tracks a gradient (which runs the same chunks in reverse; without one, `h`
/// lives per chunk only). `x` gets one gradient, `h` never enters candle's
/// graph. Elsewhere it is [`conv2d_fused`] followed by [`conv2d_sum`].
pub fn residual_block(x: &Tensor, wt: BlockWeights<'_>) -> candle_core::Result<Tensor> {
    residual_block_film(x, wt, None)
}

/// [`residual_block`] followed by FiLM: `(1 + γ) ⊙ block(x) + β` per image and channel,
/// with `film` the `(B, 2C)` rows `[γ | β]` (e.g. a linear layer of the sentence).
///
/// On the CPU with f32/f64 the FiLM runs inside the block's op, on each chunk while it is
/// in cache, and its backward pass gives `film` its gradient straight from the chunks
/// (with candle's own row sums); elsewhere it is candle's `broadcast_mul` and
/// `broadcast_add`. Both give the same forward values.
pub fn residual_block_film(
    x: &Tensor,
    wt: BlockWeights<'_>,
    film: Option<&Tensor>,
) -> candle_core::Result<Tensor> {
    block(None, x, wt, film)
}

/// [`residual_block_film`] on the channel stack `[front ⧺ x]` (`front` `(B, C_f, H, W)`,
/// `x` `(B, C_x, H, W)`, the weights' input channels `C_f + C_x`) without building it:
/// `residual_block_film(&cat_channels(front, x)?, wt, film)` with the same values, for a
/// constant `front` such as a camera image under a sentence map.
///
/// On the CPU with f32/f64 the fused op reads the front's columns straight from `front`
/// and gives only `x` a gradient: no stacked copy of the batch, and no input gradient for
/// the constant channels. A `front` that tracks a gradient, or another device, takes the
/// stacked path.
pub fn residual_block_film_stacked(
    front: &Tensor,
    x: &Tensor,
    wt: BlockWeights<'_>,
    film: Option<&Tensor>,
) -> candle_core::Result<Tensor> {
    check_front("residual_block", front, x)?;
    if !reads_in_place(front, x) {
        return block(None, &cat_channels(front, x)?, wt, film);
    }
    block(Some(front), x, wt, film)
}

/// An error naming `op` unless `front` and `x` have the same batch and image size.
pub(super) fn check_front(op: &str, front: &Tensor, x: &Tensor) -> candle_core::Result<()> {
    let ((bf, _, hf, wf), (b, _, h, w)) = (front.dims4()?, x.dims4()?);
    if (bf, hf, wf) != (b, h, w) {
        candle_core::bail!(
            "{op}: front {:?} and x {:?} differ in batch or size",
            front.shape(),
            x.shape()
        )
    }
    Ok(())
}

/// Whether the block op can read `front` in place as constant channels in front of `x`
/// (a CPU op on a front that tracks no gradient, of `x`'s dtype).
pub(super) fn reads_in_place(front: &Tensor, x: &Tensor) -> bool {
    !front.track_op() && runs_custom_ops(x) && front.dtype() == x.dtype()
}

/// The block on `[front ⧺ x]` (`x` alone without a front); see [`residual_block_film`].
fn block(
    front: Option<&Tensor>,
    x: &Tensor,
    wt: BlockWeights<'_>,
    film: Option<&Tensor>,
) -> candle_core::Result<Tensor> {
    let c_in = x.dim(1)? + front.map_or(Ok(0), |f| f.dim(1))?;
    let (b, _, h, w) = x.dims4()?;
    let geometry = checked((b, c_in, h, w), wt, film)?;
    if front.is_none() && !runs_custom_ops(x) {
        return candle_block(x, wt, film);
    }
    let (mut op, flat) = prepared(front, geometry, wt)?;
    op.keep = x.track_op() || flat.track_op() || film.is_some_and(Tensor::track_op);
    match film {
        Some(f) => x.contiguous()?.apply_op3(&flat, &f.contiguous()?, op),
        None => x.contiguous()?.apply_op2(&flat, op),
    }
}

/// The geometries `(g1, g2, gs)` of a block on `(B, C_in, H, W)` after checking the
/// weights' and the FiLM input's shapes.
pub(super) fn checked(
    (b, c_in, h, w): (usize, usize, usize, usize),
    wt: BlockWeights<'_>,
    film: Option<&Tensor>,
) -> candle_core::Result<[Im2ColGeometry; 3]> {
    let c = wt.w1.dim(0)?;
    for (name, t, want) in [
        ("w1", wt.w1, vec![c, c_in, 3, 3]),
        ("w2", wt.w2, vec![c, c, 3, 3]),
        ("ws", wt.ws, vec![c, c_in, 1, 1]),
        ("b1", wt.b1, vec![c]),
        ("b2", wt.b2, vec![c]),
        ("bs", wt.bs, vec![c]),
    ] {
        if t.dims() != want.as_slice() {
            candle_core::bail!(
                "residual_block: {name} is {:?}, expected {want:?}",
                t.shape()
            )
        }
    }
    let geo = |channels, height, width, k, stride, padding| Im2ColGeometry {
        channels,
        height,
        width,
        kernel_h: k,
        kernel_w: k,
        stride,
        padding,
    };
    let g1 = geo(c_in, h, w, 3, 2, 1);
    g1.check()?;
    if let Some(f) = film {
        if f.dims() != [b, 2 * c] {
            candle_core::bail!(
                "residual_block: film is {:?}, expected [{b}, {}]",
                f.shape(),
                2 * c
            )
        }
    }
    let (oh, ow) = (g1.out_h(), g1.out_w());
    Ok([g1, geo(c, oh, ow, 3, 1, 1), geo(c_in, h, w, 1, 2, 0)])
}

/// The block by candle's ops and [`conv2d_fused`] / [`conv2d_sum`] (devices and dtypes
/// that do not run the custom ops).
fn candle_block(
    x: &Tensor,
    wt: BlockWeights<'_>,
    film: Option<&Tensor>,
) -> candle_core::Result<Tensor> {
    let o = ConvOptions {
        stride: 2,
        padding: 1,
        relu: true,
    };
    let hh = conv2d_fused(x, wt.w1, Some(wt.b1), o)?;
    let inputs = [
        ConvInput {
            x: &hh,
            w: wt.w2,
            stride: 1,
            padding: 1,
        },
        ConvInput {
            x,
            w: wt.ws,
            stride: 2,
            padding: 0,
        },
    ];
    let y = conv2d_sum(&inputs, Some(&(wt.b2 + wt.bs)?), true)?;
    match film {
        Some(f) => film_candle(&y, f),
        None => Ok(y),
    }
}

/// The block's op (keeping nothing until its caller sets [`BlockOp::keep`]) and its flat
/// weights `[W1 | b1] ⧺ [W2 | Ws | b2 + bs]`, on the geometries from [`checked`].
pub(super) fn prepared(
    front: Option<&Tensor>,
    [g1, g2, gs]: [Im2ColGeometry; 3],
    wt: BlockWeights<'_>,
) -> candle_core::Result<(BlockOp, Tensor)> {
    let c = wt.w1.dim(0)?;
    let w1 = Tensor::cat(&[wt.w1.reshape((c, g1.rows()))?, wt.b1.reshape((c, 1))?], 1)?;
    let w2 = Tensor::cat(
        &[
            wt.w2.reshape((c, g2.rows()))?,
            wt.ws.reshape((c, gs.rows()))?,
            (wt.b2 + wt.bs)?.reshape((c, 1))?,
        ],
        1,
    )?;
    let flat = Tensor::cat(&[w1.flatten_all()?, w2.flatten_all()?], 0)?;
    let op = BlockOp {
        g1,
        g2,
        gs,
        c,
        front: front.map(|f| f.detach().contiguous()).transpose()?,
        keep: false,
        kept: std::sync::Mutex::new(None),
    };
    Ok((op, flat))
}
