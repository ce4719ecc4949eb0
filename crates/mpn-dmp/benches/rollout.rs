//! Criterion benches: operator rollout forward, forward + MSE + backward (unfused
//! `rollout` + `trajectory_mse`, and the fused `Dmp::rollout_mse`) and the fused op's two
//! matrix products alone (`Dmp::rollout_mse_gemms`, its GEMM limit), swept over batch and
//! steps (7 DOFs, 25 basis functions), plus the step-wise reference at one size.
//!
//! Set `RAYON_NUM_THREADS` (e.g. to the core count): without it candle 0.11 re-reads
//! /proc/cpuinfo on every CPU matmul and the fused op falls back to one block per thread.

use candle_core::{DType, Device, Tensor, Var};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use mpn_dmp::{trajectory_mse, Dmp, DmpConfig, DmpParams};

/// Seeded parameters (a fixed LCG: no global RNG state).
fn params(b: usize, d: usize, k: usize) -> (Var, Var, Var) {
    let mut s = 0x5eed_u64;
    let mut next = |n: usize, scale: f32| {
        let v: Vec<f32> = (0..n)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
                ((s >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * scale
            })
            .collect();
        v
    };
    let dev = Device::Cpu;
    let y0 = Var::from_vec(next(b * d, 2.0), (b, d), &dev).unwrap();
    let g = Var::from_vec(next(b * d, 2.0), (b, d), &dev).unwrap();
    let w = Var::from_vec(next(b * d * k, 200.0), (b, d, k), &dev).unwrap();
    (y0, g, w)
}

fn bench(c: &mut Criterion) {
    let (d, k) = (7, 25);
    let mut group = c.benchmark_group("rollout");
    for &steps in &[100usize, 400] {
        for &b in &[1usize, 16, 64, 256] {
            let mut dmp = Dmp::new(
                DmpConfig::new(d, k, steps, 1.0 / steps as f64),
                &Device::Cpu,
                DType::F32,
            )
            .unwrap();
            dmp.set_check_finite(false);
            let (y0, g, w) = params(b, d, k);
            let p = DmpParams::new(
                y0.as_tensor().clone(),
                g.as_tensor().clone(),
                w.as_tensor().clone(),
            );
            let target = Tensor::zeros((b, steps, d), DType::F32, &Device::Cpu).unwrap();
            let id = format!("b{b}_t{steps}");
            group.bench_function(BenchmarkId::new("forward", &id), |bench| {
                bench.iter(|| dmp.rollout(&p).unwrap())
            });
            group.bench_function(BenchmarkId::new("forward_backward", &id), |bench| {
                bench.iter(|| {
                    let y = dmp.rollout(&p).unwrap();
                    let loss = trajectory_mse(&y, &target, None).unwrap();
                    loss.backward().unwrap()
                })
            });
            group.bench_function(BenchmarkId::new("fused_forward_backward", &id), |bench| {
                bench.iter(|| {
                    let loss = dmp.rollout_mse(&p, &target, None).unwrap();
                    loss.backward().unwrap()
                })
            });
            group.bench_function(BenchmarkId::new("fused_gemms", &id), |bench| {
                bench.iter(|| dmp.rollout_mse_gemms(b, false).unwrap())
            });
            if b == 256 && steps == 400 {
                group.sample_size(10);
                group.bench_function(BenchmarkId::new("stepwise_forward", &id), |bench| {
                    bench.iter(|| dmp.rollout_stepwise(&p).unwrap())
                });
            }
        }
    }
    group.finish();
}

#[allow(missing_docs)]
mod harness {
    use super::*;
    criterion_group!(benches, bench);
}
criterion_main!(harness::benches);
