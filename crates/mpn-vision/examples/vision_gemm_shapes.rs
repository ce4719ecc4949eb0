//! gemm speed (through candle) for the matmul shapes of the encoder's chunks.
use candle_core::{Device, Tensor};
use std::time::Instant;

fn main() -> candle_core::Result<()> {
    let dev = Device::Cpu;
    // (M, K, N) = (C_out, K+1, bc·N) forward; dW: (K+1, bc·N) @ (bc·N, C_out); dcols: (K, C_out) @ (C_out, bc·N)
    for &(co, k, n) in &[(16usize, 37usize, 4096usize), (16, 154, 3072), (32, 289 + 16, 1024), (64, 577 + 32, 320), (64, 577, 1024)] {
        let w = Tensor::randn(0f32, 1., (co, k), &dev)?;
        let c = Tensor::randn(0f32, 1., (k, n), &dev)?;
        let d = Tensor::randn(0f32, 1., (co, n), &dev)?;
        let wt = w.t()?.contiguous()?;
        let fl = 2.0 * (co * k * n) as f64;
        let t = |f: &dyn Fn() -> candle_core::Result<Tensor>| -> f64 {
            let mut best = f64::INFINITY;
            for _ in 0..30 { let s = Instant::now(); f().unwrap(); best = best.min(s.elapsed().as_secs_f64()); }
            fl / best / 1e9
        };
        let f = t(&|| w.matmul(&c));
        let dw = t(&|| c.matmul(&d.t()?));
        let dw2 = t(&|| d.matmul(&c.t()?));
        let dc = t(&|| wt.matmul(&d));
        println!("C_out {co:3} K {k:3} N {n:5}: fwd {f:5.1}  dW(cols@dyT) {dw:5.1}  dW(dy@colsT) {dw2:5.1}  dcols {dc:5.1} GFLOP/s");
    }
    Ok(())
}
