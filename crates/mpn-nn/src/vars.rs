//! A VarMap's variables by name, and their seeded initialisation.
//!
//! candle's initialisers draw from the CPU's unseeded RNG, so a network built from a fresh
//! VarMap starts from other weights on every run; [`seed_init`] replaces them all from a
//! seed. The trainer, the bench and the tests of every crate above this one start from it.

use std::collections::BTreeMap;

use candle_core::{Tensor, Var};
use candle_nn::VarMap;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Sorted name → variable map of a VarMap.
pub fn named_vars(vm: &VarMap) -> BTreeMap<String, Var> {
    vm.data()
        .lock()
        .map(|d| d.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
        .unwrap_or_default()
}

/// Re-initializes every variable, in name order, from a seeded RNG: weights
/// ~ U(−1/√fan_in, 1/√fan_in) like candle's defaults, biases (and other 1-D variables) 0.
pub fn seed_init(vm: &VarMap, seed: u64) -> candle_core::Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for (name, var) in named_vars(vm) {
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let values: Vec<f32> = if name.ends_with("bias") || dims.len() < 2 {
            vec![0.0; n]
        } else {
            let fan_in: usize = dims[1..].iter().product();
            let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
            (0..n).map(|_| rng.random_range(-bound..bound)).collect()
        };
        var.set(&Tensor::from_vec(values, dims.as_slice(), var.device())?.to_dtype(var.dtype())?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::Init;

    #[test]
    fn a_seed_gives_the_same_weights_within_the_fan_in_bound_and_zero_biases(
    ) -> candle_core::Result<()> {
        let draw = |seed| -> candle_core::Result<(Vec<f32>, Vec<f32>)> {
            let vm = VarMap::new();
            let w = vm.get(
                (3, 4, 5),
                "a.weight",
                Init::Const(9.),
                DType::F32,
                &Device::Cpu,
            )?;
            let b = vm.get(3, "a.bias", Init::Const(9.), DType::F32, &Device::Cpu)?;
            seed_init(&vm, seed)?;
            Ok((w.flatten_all()?.to_vec1()?, b.to_vec1()?))
        };
        let (w, b) = draw(5)?;
        assert_eq!((w.clone(), b.clone()), draw(5)?);
        assert_ne!(w, draw(6)?.0);
        assert_eq!(b, vec![0.0; 3]);
        let bound = 1.0 / 20f32.sqrt();
        assert!(w.iter().all(|x| x.abs() <= bound), "{w:?}");
        assert!(w.iter().any(|x| x.abs() > bound / 2.0));
        Ok(())
    }
}
