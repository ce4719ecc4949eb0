//! Seeded Gaussian tensors for tests, benches and examples.
//!
//! candle's `Tensor::randn` draws from the thread's unseeded RNG on the CPU, and
//! `Device::set_seed` is an error there, so inputs drawn with it differ on every run: a
//! failure could not be replayed. [`SeededNormal`] has the same call shape as
//! `Tensor::randn`, drawn from a ChaCha stream instead.

use candle_core::{Device, FloatDType, Shape, Tensor, Var};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// A stream of normal samples; successive tensors continue the stream, so one seed covers a
/// whole test.
#[derive(Debug, Clone)]
pub struct SeededNormal(ChaCha8Rng);

impl SeededNormal {
    /// A stream seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(ChaCha8Rng::seed_from_u64(seed))
    }

    /// `Tensor::randn(mean, std, shape, device)`, from this stream.
    pub fn randn<S: Into<Shape>, T: FloatDType>(
        &mut self,
        mean: T,
        std: T,
        shape: S,
        device: &Device,
    ) -> candle_core::Result<Tensor> {
        let shape = shape.into();
        let (mean, std) = (mean.to_f64(), std.to_f64());
        let values: Vec<T> = (0..shape.elem_count())
            .map(|_| {
                let z: f64 = StandardNormal.sample(&mut self.0);
                T::from_f64(mean + std * z)
            })
            .collect();
        Tensor::from_vec(values, shape, device)
    }

    /// `Var::randn(mean, std, shape, device)`, from this stream.
    pub fn var<S: Into<Shape>, T: FloatDType>(
        &mut self,
        mean: T,
        std: T,
        shape: S,
        device: &Device,
    ) -> candle_core::Result<Var> {
        Var::from_tensor(&self.randn(mean, std, shape, device)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seed_gives_the_same_tensors_and_the_moments_of_its_distribution() -> candle_core::Result<()>
    {
        let dev = Device::Cpu;
        let draw = |seed| -> candle_core::Result<Vec<f32>> {
            let mut g = SeededNormal::new(seed);
            let a = g.randn(2f32, 0.5, (100, 100), &dev)?;
            let b = g.randn(2f32, 0.5, (100, 100), &dev)?;
            assert_ne!(a.to_vec2::<f32>()?, b.to_vec2::<f32>()?);
            a.flatten_all()?.to_vec1()
        };
        let v = draw(7)?;
        assert_eq!(v, draw(7)?);
        assert_ne!(v, draw(8)?);
        let n = v.len() as f64;
        let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let var = v
            .iter()
            .map(|&x| (f64::from(x) - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!((mean - 2.0).abs() < 0.02, "mean {mean}");
        assert!((var.sqrt() - 0.5).abs() < 0.02, "std {}", var.sqrt());
        let x = SeededNormal::new(1).var(0f64, 1., 3, &dev)?;
        assert_eq!(x.dtype(), candle_core::DType::F64);
        Ok(())
    }
}
