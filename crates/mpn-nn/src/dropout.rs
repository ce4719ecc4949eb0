//! Inverted dropout with masks from a seeded, caller-owned RNG stream.

use std::sync::{Mutex, PoisonError};

use candle_core::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{Error, Result};

/// A seeded stream of dropout masks, shared by reference by all the dropouts of a network.
///
/// Forward passes take `&self`, so the stream sits behind a mutex. Masks are drawn in the
/// order the dropouts run: a network that runs them in a fixed order and reseeds before
/// every step draws the same masks on every run.
///
/// A stream can also be split into *groups* ([`DropoutRng::reseed_groups`]): a tensor whose
/// rows are `G` equal blocks (G stochastic passes stacked along the batch) then draws each
/// block's mask from its own stream, so one batched forward pass gives exactly the masks of
/// G separate passes, each run on its own stream.
#[derive(Debug)]
pub struct DropoutRng(Mutex<Vec<ChaCha8Rng>>);

impl DropoutRng {
    /// A stream seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(Mutex::new(vec![ChaCha8Rng::seed_from_u64(seed)]))
    }

    /// Restarts the stream from `seed` (the state is replaced whole, so this also recovers
    /// a stream poisoned by a panic).
    pub fn reseed(&self, seed: u64) {
        self.reseed_groups(&[seed]);
    }

    /// One stream per group, seeded with `seeds` (see the type's docs); every mask drawn
    /// until the next reseed must have a multiple of `seeds.len()` elements. An empty
    /// `seeds` is one stream seeded 0.
    pub fn reseed_groups(&self, seeds: &[u64]) {
        let mut rng = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        *rng = if seeds.is_empty() {
            vec![ChaCha8Rng::seed_from_u64(0)]
        } else {
            seeds
                .iter()
                .map(|&s| ChaCha8Rng::seed_from_u64(s))
                .collect()
        };
        drop(rng);
        self.0.clear_poison();
    }

    /// `n` inverted-dropout mask values: `1 / keep` with probability `keep`, else 0.
    fn mask(&self, n: usize, keep: f32) -> Result<Vec<f32>> {
        let mut streams = self.0.lock().map_err(|_| Error::Poisoned)?;
        let g = streams.len();
        if !n.is_multiple_of(g) {
            return Err(Error::Groups {
                elements: n,
                groups: g,
            });
        }
        let mut out = Vec::with_capacity(n);
        for rng in streams.iter_mut() {
            out.extend((0..n / g).map(|_| {
                if rng.random::<f32>() < keep {
                    1.0 / keep
                } else {
                    0.0
                }
            }));
        }
        Ok(out)
    }
}

/// Inverted dropout (each element zeroed with probability `p`, the rest scaled by
/// `1 / (1 − p)`) whose masks come from the [`DropoutRng`] passed to [`SeededDropout::forward`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeededDropout {
    p: f32,
}

impl SeededDropout {
    /// Dropout with probability `p ∈ [0, 1)`.
    pub fn new(p: f32) -> Result<Self> {
        if !(0.0..1.0).contains(&p) {
            return Err(Error::Probability { p });
        }
        Ok(Self { p })
    }

    /// The dropout probability.
    pub fn p(&self) -> f32 {
        self.p
    }

    /// `train = Some(rng)` is training mode: `x ⊙ mask` with one mask value per element,
    /// drawn from `rng` (in `x`'s dtype, on its device). `train = None` (evaluation) and
    /// `p = 0` return `x` and draw nothing, so a disabled dropout leaves the masks of every
    /// other dropout on the stream unchanged.
    pub fn forward(&self, x: &Tensor, train: Option<&DropoutRng>) -> Result<Tensor> {
        let Some(rng) = train else {
            return Ok(x.clone());
        };
        if self.p == 0.0 {
            return Ok(x.clone());
        }
        let keep = 1.0 - self.p;
        let mask = rng.mask(x.elem_count(), keep)?;
        let mask = Tensor::from_vec(mask, x.dims(), x.device())?.to_dtype(x.dtype())?;
        Ok((x * mask)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    fn ones(n: usize) -> Tensor {
        Tensor::ones(n, DType::F32, &Device::Cpu).unwrap()
    }

    fn values(t: &Tensor) -> Vec<f32> {
        t.to_vec1::<f32>().unwrap()
    }

    #[test]
    fn grouped_streams_equal_separate_passes() {
        let d = SeededDropout::new(0.5).unwrap();
        let (x1, x3) = (ones(8), ones(24));
        let batched = DropoutRng::new(0);
        batched.reseed_groups(&[10, 11, 12]);
        let all = values(&d.forward(&x3, Some(&batched)).unwrap());
        for (k, seed) in [10u64, 11, 12].iter().enumerate() {
            let one = DropoutRng::new(*seed);
            assert_eq!(
                values(&d.forward(&x1, Some(&one)).unwrap()),
                all[k * 8..(k + 1) * 8]
            );
        }
        assert!(
            d.forward(&ones(7), Some(&batched)).is_err(),
            "7 rows do not split in 3"
        );
    }

    #[test]
    fn the_same_seed_gives_the_same_masks() {
        let d = SeededDropout::new(0.5).unwrap();
        let (a, b) = (DropoutRng::new(3), DropoutRng::new(3));
        let x = ones(256);
        let first = values(&d.forward(&x, Some(&a)).unwrap());
        assert_eq!(first, values(&d.forward(&x, Some(&b)).unwrap()));
        // The stream moves on, and reseeding restarts it.
        assert_ne!(first, values(&d.forward(&x, Some(&a)).unwrap()));
        a.reseed(3);
        assert_eq!(first, values(&d.forward(&x, Some(&a)).unwrap()));
        assert_ne!(
            first,
            values(&d.forward(&x, Some(&DropoutRng::new(4))).unwrap())
        );
    }

    #[test]
    fn masks_are_inverted_dropout() {
        let d = SeededDropout::new(0.25).unwrap();
        let y = values(&d.forward(&ones(4000), Some(&DropoutRng::new(0))).unwrap());
        assert!(y.iter().all(|v| *v == 0.0 || *v == 1.0 / 0.75));
        let kept = y.iter().filter(|v| **v > 0.0).count() as f64 / 4000.0;
        assert!((kept - 0.75).abs() < 0.03, "kept {kept}");
        let x = Tensor::ones((3, 5), DType::F64, &Device::Cpu).unwrap();
        let y = d.forward(&x, Some(&DropoutRng::new(0))).unwrap();
        assert_eq!((y.dtype(), y.dims()), (DType::F64, &[3, 5][..]));
    }

    #[test]
    fn evaluation_and_p_zero_draw_nothing() {
        let rng = DropoutRng::new(9);
        let x = ones(64);
        let on = SeededDropout::new(0.5).unwrap();
        assert_eq!(values(&on.forward(&x, None).unwrap()), values(&x));
        let off = SeededDropout::new(0.0).unwrap();
        assert_eq!(values(&off.forward(&x, Some(&rng)).unwrap()), values(&x));
        // The stream is where a fresh one starts.
        let fresh = values(&on.forward(&x, Some(&DropoutRng::new(9))).unwrap());
        assert_eq!(values(&on.forward(&x, Some(&rng)).unwrap()), fresh);
    }

    #[test]
    fn bad_probabilities_are_errors() {
        for p in [-0.1, 1.0, 1.5, f32::NAN] {
            assert!(matches!(
                SeededDropout::new(p),
                Err(Error::Probability { .. })
            ));
        }
        assert_eq!(SeededDropout::new(0.3).unwrap().p(), 0.3);
    }

    #[test]
    fn a_poisoned_stream_is_an_error_until_reseeded() {
        let rng = DropoutRng::new(1);
        let poisoned = std::thread::scope(|s| {
            s.spawn(|| {
                let _guard = rng.0.lock();
                panic!("poisoning the stream on purpose");
            })
            .join()
            .is_err()
        });
        assert!(poisoned);
        let d = SeededDropout::new(0.5).unwrap();
        assert!(matches!(
            d.forward(&ones(4), Some(&rng)),
            Err(Error::Poisoned)
        ));
        rng.reseed(1);
        let fresh = values(&d.forward(&ones(4), Some(&DropoutRng::new(1))).unwrap());
        assert_eq!(values(&d.forward(&ones(4), Some(&rng)).unwrap()), fresh);
    }
}
