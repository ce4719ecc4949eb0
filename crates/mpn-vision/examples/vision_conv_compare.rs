//! candle's conv2d vs `mpn_vision::conv::conv2d` on the encoder's 3×3 layer shapes (batch 32,
//! 64×64 input), best of N runs: `cargo run --release -p mpn-vision --example
//! vision_conv_compare`. Set `RAYON_NUM_THREADS`. (`benches/conv.rs` is the criterion version.)

use candle_core::{Device, Var};
use mpn_nn::SeededNormal;
use mpn_vision::conv::{conv2d, Im2ColGeometry};
use std::time::Instant;

fn best_ms(n: usize, mut f: impl FnMut() -> candle_core::Result<()>) -> candle_core::Result<f64> {
    f()?;
    let mut best = f64::INFINITY;
    for _ in 0..n {
        let t = Instant::now();
        f()?;
        best = best.min(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok(best)
}

fn main() -> candle_core::Result<()> {
    let mut normal = SeededNormal::new(32);
    let dev = Device::Cpu;
    println!("shape (C_in→C_out, H×W, stride) | fwd candle / ours ms | fwd+bwd candle / ours ms | ours GFLOP/s fwd, fwd+bwd");
    for (c_in, hw, c_out, s) in [
        (4, 64, 16, 2),
        (16, 32, 16, 1),
        (16, 32, 32, 2),
        (32, 16, 32, 1),
        (64, 8, 64, 1),
    ] {
        let g = Im2ColGeometry {
            channels: c_in,
            height: hw,
            width: hw,
            kernel_h: 3,
            kernel_w: 3,
            stride: s,
            padding: 1,
        };
        let fl = g.flops(32, c_out);
        let x = Var::from_tensor(&normal.randn(0f32, 1., (32, c_in, hw, hw), &dev)?)?;
        let w = Var::from_tensor(&normal.randn(0f32, 0.2, (c_out, c_in, 3, 3), &dev)?)?;
        let cf = best_ms(5, || x.conv2d(&w, 1, s, 1, 1).map(|_| ()))?;
        let of = best_ms(20, || conv2d(&x, &w, s, 1).map(|_| ()))?;
        let cb = best_ms(3, || {
            x.conv2d(&w, 1, s, 1, 1)?.sum_all()?.backward().map(|_| ())
        })?;
        let ob = best_ms(20, || {
            conv2d(&x, &w, s, 1)?.sum_all()?.backward().map(|_| ())
        })?;
        println!(
            "{c_in:2}→{c_out:2}, {hw}×{hw}, s{s} | {cf:6.2} / {of:5.2} | {cb:7.2} / {ob:6.2} | {:.0}, {:.0}",
            fl / of / 1e6,
            3.0 * fl / ob / 1e6
        );
    }
    Ok(())
}
