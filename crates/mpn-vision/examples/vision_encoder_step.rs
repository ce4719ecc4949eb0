//! Quick timing of the encoder's forward and forward+backward pass (batch 32, best of 12),
//! plus a 1024² matmul for reference: `cargo run --release -p mpn-vision --example
//! vision_encoder_step [SIZE…]` (default sizes 64 and 96). Set `RAYON_NUM_THREADS`.

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use mpn_nn::{DropoutRng, SeededNormal};
use mpn_vision::{ImageEncoder, ResidualEncoder, ResidualEncoderConfig};
use std::time::Instant;

/// Forward FLOPs (2 per multiply–add) of the encoder's convolutions.
fn conv_flops(cfg: &ResidualEncoderConfig, batch: usize) -> f64 {
    let (mut h, mut w, mut c_in) = (cfg.image_height, cfg.image_width, cfg.image_channels + 1);
    let mut total = 0.0;
    for &c in &cfg.channels {
        let (oh, ow) = (h.div_ceil(2), w.div_ceil(2));
        let px = (batch * oh * ow) as f64;
        total += 2.0 * px * (c * c_in * 9 + c * c * 9 + c * c_in) as f64;
        (h, w, c_in) = (oh, ow, c);
    }
    total
}

fn best_ms(n: usize, mut f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<f64> {
    f()?;
    let mut best = f64::INFINITY;
    for _ in 0..n {
        let t = Instant::now();
        f()?;
        best = best.min(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok(best)
}

fn main() -> anyhow::Result<()> {
    let mut normal = SeededNormal::new(33);
    let dev = Device::Cpu;
    let a = normal.randn(0f32, 1., (1024, 1024), &dev)?;
    let mm = best_ms(20, || Ok(a.matmul(&a).map(|_| ())?))?;
    let mm_gf = 2.0 * 1024f64.powi(3) / mm / 1e6;
    println!("matmul 1024²: {mm:.2} ms = {mm_gf:.0} GFLOP/s");
    let sizes: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let sizes = if sizes.is_empty() {
        vec![64, 96]
    } else {
        sizes
    };
    for hw in sizes {
        let mut cfg = ResidualEncoderConfig::quick();
        (cfg.image_height, cfg.image_width) = (hw, hw);
        let vm = VarMap::new();
        let enc = ResidualEncoder::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev))?;
        mpn_nn::seed_init(&vm, 3)?;
        let img = normal.randn(0f32, 1., (32, 3, hw, hw), &dev)?;
        let s = normal.randn(0f32, 1., (32, cfg.sentence_dim), &dev)?;
        let rng = DropoutRng::new(0);
        let fwd = best_ms(12, || Ok(enc.encode_t(&img, &s, None).map(|_| ())?))?;
        let step = best_ms(12, || {
            let e = enc.encode_t(&img, &s, Some(&rng))?;
            e.sqr()?.mean_all()?.backward()?;
            Ok(())
        })?;
        let f = conv_flops(&cfg, 32);
        println!(
            "{hw}×{hw}, batch 32: forward {fwd:.1} ms ({:.0} GFLOP/s), forward+backward \
             {step:.1} ms ({:.0} GFLOP/s = {:.0} % of matmul)",
            f / fwd / 1e6,
            3.0 * f / step / 1e6,
            300.0 * f / step / 1e6 / mm_gf
        );
    }
    Ok(())
}
