//! candle's `conv2d` vs `mpn_vision::conv` (forward, forward + backward), the encoder's
//! training step, and a 1024² matmul as the machine's reference speed. Seeded inputs.
//!
//! `cargo bench -p mpn-vision --bench conv` (set `RAYON_NUM_THREADS` to the core count: candle
//! 0.11 otherwise re-reads `/proc/cpuinfo` on every matmul).

// criterion_group! generates an undocumented public fn.
#![allow(missing_docs)]

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use mpn_nn::DropoutRng;
use mpn_vision::conv::{conv2d_fused, ConvOptions, Im2ColGeometry};
use mpn_vision::{ImageEncoder, ResidualEncoder, ResidualEncoderConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Duration;

fn seeded(shape: &[usize], seed: u64, scale: f32) -> Tensor {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(-scale..scale)).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

/// (C_in, H = W, C_out, stride): the encoder's 3×3 convolutions at 64×64 input, batch 32.
const SHAPES: [(usize, usize, usize, usize); 4] = [
    (4, 64, 16, 2),
    (16, 32, 16, 1),
    (16, 32, 32, 2),
    (64, 8, 64, 1),
];
const BATCH: usize = 32;

fn convolutions(c: &mut Criterion) {
    let mut g = c.benchmark_group("conv3x3_b32");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    for (i, &(c_in, hw, c_out, stride)) in SHAPES.iter().enumerate() {
        let geo = Im2ColGeometry {
            channels: c_in,
            height: hw,
            width: hw,
            kernel_h: 3,
            kernel_w: 3,
            stride,
            padding: 1,
        };
        let flops = geo.flops(BATCH, c_out);
        let name = format!("{c_in}to{c_out}_{hw}px_s{stride}");
        let x = Var::from_tensor(&seeded(&[BATCH, c_in, hw, hw], 10 + i as u64, 1.0)).unwrap();
        let w = Var::from_tensor(&seeded(&[c_out, c_in, 3, 3], 20 + i as u64, 0.2)).unwrap();
        let opt = ConvOptions {
            stride,
            padding: 1,
            relu: false,
        };
        g.throughput(Throughput::Elements(flops as u64));
        g.bench_function(BenchmarkId::new("fwd/candle", &name), |b| {
            b.iter(|| x.conv2d(&w, 1, stride, 1, 1).unwrap())
        });
        g.bench_function(BenchmarkId::new("fwd/mpn", &name), |b| {
            b.iter(|| conv2d_fused(&x, &w, None, opt).unwrap())
        });
        g.throughput(Throughput::Elements(3 * flops as u64));
        g.bench_function(BenchmarkId::new("fwd_bwd/candle", &name), |b| {
            b.iter(|| {
                let y = x.conv2d(&w, 1, stride, 1, 1).unwrap();
                y.sum_all().unwrap().backward().unwrap()
            })
        });
        g.bench_function(BenchmarkId::new("fwd_bwd/mpn", &name), |b| {
            b.iter(|| {
                let y = conv2d_fused(&x, &w, None, opt).unwrap();
                y.sum_all().unwrap().backward().unwrap()
            })
        });
    }
    g.finish();
}

fn encoder_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("encoder_b32");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(4));
    for hw in [64, 96] {
        let mut cfg = ResidualEncoderConfig::quick();
        cfg.image_height = hw;
        cfg.image_width = hw;
        let vm = VarMap::new();
        let enc =
            ResidualEncoder::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))
                .unwrap();
        mpn_nn::seed_init(&vm, 3).unwrap();
        let img = seeded(&[BATCH, 3, hw, hw], 1, 1.0);
        let s = seeded(&[BATCH, cfg.sentence_dim], 2, 1.0);
        let rng = DropoutRng::new(0);
        g.bench_function(BenchmarkId::new("fwd", hw), |b| {
            b.iter(|| enc.encode_t(&img, &s, None).unwrap())
        });
        g.bench_function(BenchmarkId::new("fwd_bwd", hw), |b| {
            b.iter(|| {
                let e = enc.encode_t(&img, &s, Some(&rng)).unwrap();
                e.sqr().unwrap().mean_all().unwrap().backward().unwrap()
            })
        });
    }
    g.finish();
}

fn matmul_reference(c: &mut Criterion) {
    let mut g = c.benchmark_group("matmul");
    g.sample_size(20);
    let a = seeded(&[1024, 1024], 3, 1.0);
    g.throughput(Throughput::Elements(2 * 1024u64.pow(3)));
    g.bench_function("1024x1024", |b| b.iter(|| a.matmul(&a).unwrap()));
    g.finish();
}

criterion_group!(benches, matmul_reference, convolutions, encoder_step);
criterion_main!(benches);
