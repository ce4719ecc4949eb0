//! Integration tests of the public `mpn-dmp` API.

mod bad_input;
mod fused;
mod gradients;
mod loss;
mod properties;
mod reference;

use candle_core::{DType, Device, Tensor};
use mpn_dmp::{Dmp, DmpConfig, DmpParams};

/// Deterministic pseudo-random numbers in [-1, 1) (tests must not depend on global state).
pub fn lcg(seed: u64, n: usize) -> Vec<f64> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        })
        .collect()
}

/// Random parameters (B, D, K) in the given dtype.
pub fn random_params(dmp: &Dmp, b: usize, seed: u64, w_scale: f64, dtype: DType) -> DmpParams {
    let c = dmp.config();
    let (d, k) = (c.dofs, c.basis);
    let t = |v: Vec<f64>, shape: &[usize]| {
        Tensor::from_vec(v, shape, &Device::Cpu)
            .unwrap()
            .to_dtype(dtype)
            .unwrap()
    };
    let y0 = t(lcg(seed, b * d), &[b, d]);
    let goal = t(lcg(seed + 1, b * d), &[b, d]);
    let w = t(
        lcg(seed + 2, b * d * k)
            .into_iter()
            .map(|x| x * w_scale)
            .collect(),
        &[b, d, k],
    );
    DmpParams::new(y0, goal, w)
}

/// A DMP on the CPU.
pub fn dmp(cfg: DmpConfig, dtype: DType) -> Dmp {
    Dmp::new(cfg, &Device::Cpu, dtype).unwrap()
}

/// Max |a − b| / max(1, max |b|).
pub fn rel_err(a: &Tensor, b: &Tensor) -> f64 {
    let a = a
        .to_dtype(DType::F64)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f64>()
        .unwrap();
    let b = b
        .to_dtype(DType::F64)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f64>()
        .unwrap();
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(1.0f64, |m, x| m.max(x.abs()));
    a.iter()
        .zip(&b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}
