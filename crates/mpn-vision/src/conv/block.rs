//! [`BlockOp`]: a whole residual block (conv1 + ReLU, then conv2 + 1×1 shortcut + biases +
//! ReLU, then optionally FiLM) as one custom op that keeps `h` for its backward pass when a
//! gradient is tracked (per chunk only otherwise); its entry points are in `residual`, and
//! `trunk` chains several.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, Layout, Shape, Tensor, WithDType};

use super::chunk::{
    chunk_images, images_product, sum_transposed, to_matrix, weight_grad_part, Pass,
};
use super::film::{film_grad, film_in_place, film_scale_in_place};
use super::im2col::{col2im, stacked_cols, Im2ColGeometry};
use super::{contiguous, pool, slices_of, transposed_vec, Float};
use mpn_nn::gemm::{matmul, Mat};

/// What a block's forward pass keeps for its backward pass: `h = relu(conv1(x) + b1)` and,
/// under FiLM, the block's output before FiLM (the op's own output otherwise).
pub(super) type Kept = (Tensor, Option<Tensor>);

/// The whole residual block as one custom op on `(x, [W1 | b1] ⧺ [W2 | Ws | b2 + bs])`, or
/// with FiLM on `(x, weights, film)`; see [`super::residual_block_film`].
#[derive(Debug)]
pub(super) struct BlockOp {
    /// conv1 on `x`: 3×3, stride 2, padding 1.
    pub(super) g1: Im2ColGeometry,
    /// conv2 on `h`: 3×3, stride 1, padding 1.
    pub(super) g2: Im2ColGeometry,
    /// shortcut on `x`: 1×1, stride 2, no padding.
    pub(super) gs: Im2ColGeometry,
    pub(super) c: usize,
    /// Constant channels `(B, C_f, H, W)` stacked in front of the op's input `x` (the
    /// camera image under a sentence map): they enter the columns but get no gradient.
    /// `g1` and `gs` span the whole stack.
    pub(super) front: Option<Tensor>,
    /// Whether a gradient will be asked for (any input tracks one): only then does the
    /// forward pass keep `h` (and, under FiLM, its output before FiLM) for the whole batch.
    pub(super) keep: bool,
    /// What the forward pass kept for the backward pass (`(B, C, H', W')` each).
    pub(super) kept: std::sync::Mutex<Option<Kept>>,
}

impl BlockOp {
    fn n(&self) -> usize {
        self.g1.pixels()
    }

    /// Rows of conv1's stacked columns `[im2col(x); 1]`.
    pub(super) fn k1(&self) -> usize {
        self.g1.rows() + 1
    }

    /// Rows of the second matmul's stacked columns `[im2col(h); im2col₁ₓ₁(x); 1]`.
    pub(super) fn k2(&self) -> usize {
        self.g2.rows() + self.gs.rows() + 1
    }

    /// Images per chunk, sized by the larger of the two column matrices.
    fn chunk(&self, b: usize, elem: usize, pass: Pass) -> usize {
        chunk_images(b, self.k1().max(self.k2()), self.n(), elem, pass)
    }

    /// Channels of [`Self::front`].
    fn front_channels(&self) -> usize {
        self.front.as_ref().map_or(0, |f| f.dim(1).unwrap_or(0))
    }

    /// `g` (over the whole stack) split into its front part and the part of `x`.
    pub(super) fn split(&self, g: &Im2ColGeometry) -> (Im2ColGeometry, Im2ColGeometry) {
        let cf = self.front_channels();
        let part = |channels| Im2ColGeometry { channels, ..*g };
        (part(cf), part(g.channels - cf))
    }

    /// The batch size of an input `x` of shape `shape`, or an error if it does not fit.
    pub(super) fn batch(&self, shape: &Shape) -> candle_core::Result<usize> {
        self.split(&self.g1).1.batch(shape)
    }

    /// The output shape `(B, C, H', W')` for `b` images.
    pub(super) fn out_shape(&self, b: usize) -> Shape {
        Shape::from((b, self.c, self.g1.out_h(), self.g1.out_w()))
    }

    /// Length of the flat weights `[W1 | b1] ⧺ [W2 | Ws | b2 + bs]`.
    pub(super) fn weights_len(&self) -> usize {
        self.c * (self.k1() + self.k2())
    }

    /// `f` of the front's values (`None` without a front), borrowed from its storage.
    pub(super) fn with_front<T: Float, R>(
        &self,
        f: impl FnOnce(Option<&[T]>) -> candle_core::Result<R>,
    ) -> candle_core::Result<R> {
        let guard = self.front.as_ref().map(Tensor::storage_and_layout);
        let front = guard
            .as_ref()
            .map(|g| slices_of::<T>(std::slice::from_ref(g)))
            .transpose()?;
        f(front.map(|v| v[0]))
    }

    /// The stacked columns of `[front ⧺ x]` on geometry `g`, after those of `before`:
    /// stacking the columns of the front and of `x` gives the rows of the stack's.
    fn stacked<'a, T: Float>(
        &self,
        before: Option<(&'a [T], &'a Im2ColGeometry)>,
        front: Option<&'a [T]>,
        x: &'a [T],
        g: &Im2ColGeometry,
        bc: usize,
    ) -> Vec<T> {
        let (gf, gx) = self.split(g);
        let mut inputs: Vec<(&[T], &Im2ColGeometry)> = before.into_iter().collect();
        if let Some(f) = front {
            inputs.push((f, &gf));
        }
        inputs.push((x, &gx));
        stacked_cols(&inputs, bc)
    }

    fn cols1<T: Float>(&self, front: Option<&[T]>, x: &[T], bc: usize) -> Vec<T> {
        self.stacked(None, front, x, &self.g1, bc)
    }

    fn cols2<T: Float>(&self, h: &[T], front: Option<&[T]>, x: &[T], bc: usize) -> Vec<T> {
        self.stacked(Some((h, &self.g2)), front, x, &self.gs, bc)
    }

    /// The output; `film` is the `(B, 2C)` FiLM input when the op has one.
    pub(super) fn fwd<T: Float>(
        &self,
        (front, x): (Option<&[T]>, &[T]),
        b: usize,
        w: &[T],
        film: Option<&[T]>,
    ) -> candle_core::Result<Vec<T>> {
        let (c, n, k1, k2) = (self.c, self.n(), self.k1(), self.k2());
        let (gf, gx) = self.split(&self.g1);
        let (img, img_f) = (gx.image_len(), gf.image_len());
        let per = c * n;
        let mut out = pool::zeroed::<T>(b * per);
        // Without a backward pass to come, `h` lives only as long as its chunk's products.
        let mut h = pool::zeroed::<T>(if self.keep { b * per } else { 0 });
        let mut pre = pool::zeroed::<T>(if film.is_some() && self.keep {
            b * per
        } else {
            0
        });
        let dev = candle_core::Device::Cpu;
        if !out.is_empty() {
            let chunk = self.chunk(b, std::mem::size_of::<T>(), Pass::Forward);
            let w1 = Mat::rows(&w[..c * k1], c, k1, k1);
            let w2 = Mat::rows(&w[c * k1..], c, k2, k2);
            let n_chunks = b.div_ceil(chunk);
            let pre_chunks = optional_chunks(&mut pre, chunk * per, n_chunks);
            let chunks = out
                .chunks_mut(chunk * per)
                .zip(optional_chunks(&mut h, chunk * per, n_chunks))
                .zip(pre_chunks);
            pool::map(chunks.collect(), |ci, ((out_c, h_c), pre_c)| {
                let (b0, bc) = (ci * chunk, out_c.len() / per);
                let x_c = &x[b0 * img..(b0 + bc) * img];
                let f_c = front.map(|f| &f[b0 * img_f..(b0 + bc) * img_f]);
                let mut scratch = Vec::new();
                let h_c = match h_c {
                    Some(h_c) => h_c,
                    None => {
                        scratch.resize(bc * per, T::default());
                        &mut scratch[..]
                    }
                };
                images_product(w1, &self.cols1(f_c, x_c, bc), bc, n, true, h_c)?;
                let cols2 = self.cols2(h_c, f_c, x_c, bc);
                let film_c = film.map(|f| &f[b0 * 2 * c..(b0 + bc) * 2 * c]);
                match (film_c, pre_c) {
                    // Kept for the backward pass: the output before FiLM, then FiLM'd.
                    (Some(f), Some(pre_c)) => {
                        images_product(w2, &cols2, bc, n, true, pre_c)?;
                        out_c.copy_from_slice(pre_c);
                        film_in_place(out_c, f, c, n);
                    }
                    (f, _) => {
                        images_product(w2, &cols2, bc, n, true, out_c)?;
                        if let Some(f) = f {
                            film_in_place(out_c, f, c, n);
                        }
                    }
                }
                Ok(())
            })?;
        }
        if self.keep {
            let shape = self.out_shape(b);
            let h = Tensor::from_vec(h, shape.clone(), &dev)?;
            let pre = match film {
                Some(_) => Some(Tensor::from_vec(pre, shape, &dev)?),
                None => None,
            };
            if let Ok(mut slot) = self.kept.lock() {
                *slot = Some((h, pre));
            }
        }
        Ok(out)
    }

    /// `dx` (empty unless wanted), the flat weight gradient and the FiLM input's gradient
    /// (each if wanted). `y` is the block's output before FiLM (its output without FiLM).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn bwd_cpu<T: Float>(
        &self,
        x: &Tensor,
        h: &Tensor,
        w: &Tensor,
        film: Option<&Tensor>,
        y: &Tensor,
        dy: &Tensor,
        want: Wanted,
    ) -> candle_core::Result<(Vec<T>, Option<Tensor>, Option<Tensor>)> {
        let Wanted {
            x: want_x,
            w: want_w,
            film: want_f,
        } = want;
        let (c, n, k1, k2) = (self.c, self.n(), self.k1(), self.k2());
        let r2 = self.g2.rows();
        let ((g1f, g1x), (gsf, gsx)) = (self.split(&self.g1), self.split(&self.gs));
        let (img, img_f) = (g1x.image_len(), g1f.image_len());
        let b = x.dim(0)?;
        let chunk = self.chunk(b, std::mem::size_of::<T>(), Pass::Backward);
        let n_chunks = b.div_ceil(chunk);
        // Transposed weights without the bias column, for the input gradients.
        let w = w.detach();
        let w1 = w.narrow(0, 0, c * k1)?.reshape((c, k1))?;
        let w2 = w.narrow(0, c * k1, c * k2)?.reshape((c, k2))?;
        // Input gradients for the rows of `x`'s channels only (the front's follow conv2's
        // rows in the shortcut part and come first in conv1's).
        let (r1, rs) = (g1x.rows(), gsx.rows());
        let w1t: Vec<T> = transposed_vec(&w1.narrow(1, g1f.rows(), r1)?)?;
        let w2t: Vec<T> = transposed_vec(&w2.narrow(1, 0, r2 + gsf.rows() + rs)?)?;
        let (w1t, w2t) = (
            Mat::rows(&w1t, r1, c, c),
            Mat::rows(&w2t, r2 + gsf.rows() + rs, c, c),
        );
        let rows_s = r2 + gsf.rows()..r2 + gsf.rows() + rs;
        let mut dx = pool::zeroed::<T>(if want_x { b * img } else { 0 });
        let dx_chunks = optional_chunks(&mut dx, chunk * img, n_chunks);
        let ts: Vec<Tensor> = [x, h, y, dy]
            .into_iter()
            .chain(film)
            .chain(self.front.as_ref())
            .map(|t| t.detach().contiguous())
            .collect::<candle_core::Result<_>>()?;
        let guards: Vec<_> = ts.iter().map(Tensor::storage_and_layout).collect();
        let sl = slices_of::<T>(&guards)?;
        let (x, h, y, dy) = (sl[0], sl[1], sl[2], sl[3]);
        let film_at = 4;
        let front_at = film_at + usize::from(film.is_some());
        let film = film.map(|_| sl[film_at]);
        let front = self.front.as_ref().map(|_| sl[front_at]);
        let per = c * n;
        let parts = pool::map(dx_chunks, |ci, mut dx_c| {
            let (b0, bc) = (ci * chunk, chunk.min(b - ci * chunk));
            let bn = bc * n;
            let x_c = &x[b0 * img..(b0 + bc) * img];
            let f_c = front.map(|f| &f[b0 * img_f..(b0 + bc) * img_f]);
            let span = b0 * per..(b0 + bc) * per;
            let (h_c, y_c, dy_c) = (&h[span.clone()], &y[span.clone()], &dy[span]);
            // FiLM: out = (1 + γ) ⊙ y + β, so dy → (1 + γ) ⊙ dy and the FiLM input's parts.
            let (dy_c, dfilm) = match film {
                Some(f) => {
                    let f_c = &f[b0 * 2 * c..(b0 + bc) * 2 * c];
                    let dfilm = want_f.then(|| film_grad(dy_c, y_c, c, n));
                    let mut d = dy_c.to_vec();
                    film_scale_in_place(&mut d, f_c, c, n);
                    (std::borrow::Cow::Owned(d), dfilm)
                }
                None => (std::borrow::Cow::Borrowed(dy_c), None),
            };
            // Second matmul: y = relu(W2 @ [cols(h); cols(x); 1]).
            let d2 = to_matrix(&dy_c, Some(y_c), c, bc, n);
            let d2 = Mat::rows(&d2, c, bn, bn);
            let dw2t = weight_grad_part(want_w, k2, d2, || self.cols2(h_c, f_c, x_c, bc))?;
            let mut dc = matmul(w2t, d2)?; // (K2 + Ks, bc·N)
            let mut dh = vec![T::default(); bc * per];
            col2im(&mut dc[..r2 * bn], bc, &self.g2, &mut dh, false);
            if let Some(dx_c) = dx_c.as_deref_mut() {
                col2im(
                    &mut dc[rows_s.start * bn..rows_s.end * bn],
                    bc,
                    &gsx,
                    dx_c,
                    false,
                );
            }
            // First matmul: h = relu(W1 @ [cols(x); 1]).
            let d1 = to_matrix(&dh, Some(h_c), c, bc, n);
            let d1 = Mat::rows(&d1, c, bn, bn);
            let dw1t = weight_grad_part(want_w, k1, d1, || self.cols1(f_c, x_c, bc))?;
            if let Some(dx_c) = dx_c.as_deref_mut() {
                let mut dc = matmul(w1t, d1)?; // (rows of `x`'s channels, bc·N)
                col2im(&mut dc, bc, &g1x, dx_c, false);
            }
            Ok(((dw1t, dw2t), dfilm))
        })?;
        let (parts, dfilm): (Vec<_>, Vec<_>) = parts.into_iter().unzip();
        let dfilm = if want_f {
            let d: Vec<T> = dfilm.into_iter().flatten().flatten().collect();
            Some(Tensor::from_vec(d, (b, 2 * c), &candle_core::Device::Cpu)?)
        } else {
            None
        };
        let dw = if want_w {
            let (p1, p2): (Vec<_>, Vec<_>) = parts.into_iter().unzip();
            let d1 = sum_transposed(p1, (k1, c))?;
            let d2 = sum_transposed(p2, (k2, c))?;
            match (d1, d2) {
                (Some(d1), Some(d2)) => {
                    Some(Tensor::cat(&[d1.flatten_all()?, d2.flatten_all()?], 0)?)
                }
                _ => None,
            }
        } else {
            None
        };
        Ok((dx, dw, dfilm))
    }

    /// The backward pass: gradients of `x`, the weights and the FiLM input (each if tracked).
    fn bwd_all(
        &self,
        x: &Tensor,
        w: &Tensor,
        film: Option<&Tensor>,
        res: &Tensor,
        dy: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let want = Wanted::tracked(x, w, film);
        if want.none() {
            return Ok((None, None, None));
        }
        let (h, y) = self.state(film.is_some(), res)?;
        let dev = candle_core::Device::Cpu;
        with_float!(self.name(), dy.dtype(), T => {
            let (dx, dw, df) = self.bwd_cpu::<T>(x, &h, w, film, &y, dy, want)?;
            let dx = if want.x {
                Some(Tensor::from_vec(dx, x.shape(), &dev)?)
            } else {
                None
            };
            Ok((dx, dw, df))
        })
    }

    /// What the forward pass kept, `h` and the output before FiLM (`res`, the op's output,
    /// without FiLM). Kept, not taken, so that a second backward pass over the same graph
    /// works too.
    pub(super) fn state(&self, film: bool, res: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
        let (h, pre) = self
            .kept
            .lock()
            .ok()
            .and_then(|k| k.clone())
            .ok_or_else(|| {
                candle_core::Error::Msg("mpn-residual-block: no forward state".into())
            })?;
        let y = match (film, pre) {
            (false, _) => res.clone(),
            (true, Some(pre)) => pre,
            (true, None) => candle_core::bail!("mpn-residual-block: no output before FiLM"),
        };
        Ok((h, y))
    }

    fn name(&self) -> &'static str {
        "mpn-residual-block"
    }

    /// The forward pass on CPU storages (`film` the FiLM input's, when the op has one).
    fn cpu_fwd_all(
        &self,
        (s1, l1): (&CpuStorage, &Layout),
        (s2, l2): (&CpuStorage, &Layout),
        film: Option<(&CpuStorage, &Layout)>,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let b = self.batch(l1.shape())?;
        let name = BlockOp::name(self);
        let out = with_float!(name, s1.dtype(), T => {
            let x = contiguous::<T>(s1, l1, name)?;
            let w = contiguous::<T>(s2, l2, name)?;
            let f = film.map(|(s, l)| contiguous::<T>(s, l, name)).transpose()?;
            let out = self.with_front(|front| self.fwd((front, x), b, w, f))?;
            T::to_cpu_storage_owned(out)
        });
        Ok((out, self.out_shape(b)))
    }
}

/// Which gradients a backward pass computes.
#[derive(Debug, Clone, Copy)]
pub(super) struct Wanted {
    pub(super) x: bool,
    pub(super) w: bool,
    pub(super) film: bool,
}

impl Wanted {
    /// The gradients of the op's inputs that the graph tracks.
    pub(super) fn tracked(x: &Tensor, w: &Tensor, film: Option<&Tensor>) -> Self {
        Self {
            x: x.track_op(),
            w: w.track_op(),
            film: film.is_some_and(Tensor::track_op),
        }
    }

    /// No gradient at all: the backward pass has nothing to compute.
    pub(super) fn none(self) -> bool {
        !self.x && !self.w && !self.film
    }
}

/// `buf` in pieces of `len` as `Some`, or `n` times `None` when `buf` is empty (an output
/// that is not computed).
fn optional_chunks<T>(buf: &mut [T], len: usize, n: usize) -> Vec<Option<&mut [T]>> {
    if buf.is_empty() {
        (0..n).map(|_| None).collect()
    } else {
        buf.chunks_mut(len.max(1)).map(Some).collect()
    }
}

film_custom_ops!(BlockOp);
