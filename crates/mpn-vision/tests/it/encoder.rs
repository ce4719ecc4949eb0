//! The residual encoder: shapes, gradients, dropout, errors, weight names.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use mpn_nn::{DropoutRng, SeededNormal};
use mpn_vision::{
    normalize_batch_hwc_u8, Error, ImageEncoder, Normalization, Pooling, ResidualEncoder,
    ResidualEncoderConfig,
};

fn build(cfg: &ResidualEncoderConfig) -> (VarMap, ResidualEncoder) {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let enc = ResidualEncoder::new(cfg, vb).unwrap();
    mpn_nn::seed_init(&vm, 1).unwrap();
    (vm, enc)
}

/// Largest absolute element-wise difference of two tensors.
fn diff(x: &Tensor, y: &Tensor) -> f32 {
    (x - y)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

fn inputs(cfg: &ResidualEncoderConfig, b: usize) -> (Tensor, Tensor) {
    let mut normal = SeededNormal::new(22);
    let dev = Device::Cpu;
    let img = normal
        .randn(
            0f32,
            1.,
            (b, cfg.image_channels, cfg.image_height, cfg.image_width),
            &dev,
        )
        .unwrap();
    let s = normal.randn(0f32, 1., (b, cfg.sentence_dim), &dev).unwrap();
    (img, s)
}

#[test]
fn output_shape_for_both_poolings_and_odd_sizes() {
    for pooling in [Pooling::Flatten, Pooling::GlobalAvg] {
        let mut cfg = ResidualEncoderConfig::tiny();
        cfg.pooling = pooling;
        cfg.image_height = 21;
        cfg.image_width = 34;
        let (_vm, enc) = build(&cfg);
        let (img, s) = inputs(&cfg, 3);
        let e = enc.encode_t(&img, &s, None).unwrap();
        assert_eq!(e.dims(), &[3, cfg.out_dim]);
        assert_eq!(enc.out_dim(), cfg.out_dim);
        let f = enc.features(&img, &s).unwrap();
        assert_eq!(f.dims(), &[3, cfg.pooled_dim()]);
    }
}

#[test]
fn every_parameter_gets_a_nonzero_gradient() {
    let cfg = ResidualEncoderConfig::tiny();
    let (vm, enc) = build(&cfg);
    let (img, s) = inputs(&cfg, 4);
    let rng = DropoutRng::new(0);
    let e = enc.encode_t(&img, &s, Some(&rng)).unwrap();
    let grads = e.sqr().unwrap().mean_all().unwrap().backward().unwrap();
    let data = vm.data().lock().unwrap();
    // 1 sentence map + 3 blocks × 3 convs + head, each weight + bias.
    assert_eq!(data.len(), 2 * (1 + 3 * 3 + 1));
    for (name, var) in data.iter() {
        let g = grads
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("no gradient for {name}"));
        let norm = g
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(norm > 0.0 && norm.is_finite(), "{name}: |grad| = {norm}");
    }
}

#[test]
fn weight_names_are_stable() {
    let cfg = ResidualEncoderConfig::tiny();
    let (vm, _enc) = build(&cfg);
    let data = vm.data().lock().unwrap();
    let mut names: Vec<&str> = data.keys().map(String::as_str).collect();
    names.sort_unstable();
    for want in [
        "sentence_map.weight",
        "sentence_map.bias",
        "blocks.0.conv1.weight",
        "blocks.0.conv2.bias",
        "blocks.2.shortcut.weight",
        "head.weight",
        "head.bias",
    ] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    // The first block sees the 3 image channels and the sentence map.
    let c = cfg.channels[0];
    assert_eq!(
        data["blocks.0.conv1.weight"].as_tensor().dims(),
        &[c, 4, 3, 3]
    );
    assert_eq!(
        data["blocks.0.shortcut.weight"].as_tensor().dims(),
        &[c, 4, 1, 1]
    );
    assert_eq!(
        data["sentence_map.weight"].as_tensor().dims(),
        &[cfg.image_height * cfg.image_width, cfg.sentence_dim]
    );
}

#[test]
fn dropout_only_in_training() {
    let mut cfg = ResidualEncoderConfig::tiny();
    cfg.dropout = 0.5;
    let (_vm, enc) = build(&cfg);
    let (img, s) = inputs(&cfg, 2);
    let a = enc.encode_t(&img, &s, None).unwrap();
    let b = enc.encode_t(&img, &s, None).unwrap();
    assert_eq!(diff(&a, &b), 0.0, "eval must be deterministic");
    let rng = DropoutRng::new(5);
    let t = enc.encode_t(&img, &s, Some(&rng)).unwrap();
    assert!(diff(&a, &t) > 0.0, "train mode must apply dropout");
    // The masks come from the caller's stream: the same seed gives the same output.
    assert!(diff(&t, &enc.encode_t(&img, &s, Some(&rng)).unwrap()) > 0.0);
    rng.reseed(5);
    assert_eq!(diff(&t, &enc.encode_t(&img, &s, Some(&rng)).unwrap()), 0.0);
}

#[test]
fn the_sentence_changes_the_embedding() {
    let cfg = ResidualEncoderConfig::tiny();
    let (_vm, enc) = build(&cfg);
    let (img, s) = inputs(&cfg, 2);
    let a = enc.encode_t(&img, &s, None).unwrap();
    let b = enc.encode_t(&img, &(s * 2.0).unwrap(), None).unwrap();
    let d = (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(d > 1e-6, "{d}");
}

#[test]
fn without_the_sentence_channel_the_sentence_acts_only_through_film() {
    let mut cfg = ResidualEncoderConfig::tiny();
    cfg.sentence_channel = false;
    // No FiLM: no sentence weights at all, and the sentence cannot change the output.
    let (vm, enc) = build(&cfg);
    {
        let data = vm.data().lock().unwrap();
        assert!(data.keys().all(|k| !k.starts_with("sentence_map")));
        // The first convolutions see only the image's channels.
        assert_eq!(
            data["blocks.0.conv1.weight"].as_tensor().dims(),
            &[cfg.channels[0], 3, 3, 3]
        );
    }
    let (img, s) = inputs(&cfg, 2);
    let a = enc.encode_t(&img, &s, None).unwrap();
    let b = enc.encode_t(&img, &(s * 2.0).unwrap(), None).unwrap();
    assert_eq!(a.dims(), &[2, cfg.out_dim]);
    assert_eq!(diff(&a, &b), 0.0);
    // With FiLM the sentence still conditions the features.
    cfg.film = true;
    let (_vm, enc) = build(&cfg);
    let (img, s) = inputs(&cfg, 2);
    let a = enc.encode_t(&img, &s, None).unwrap();
    let b = enc.encode_t(&img, &(s * 2.0).unwrap(), None).unwrap();
    assert!(diff(&a, &b) > 1e-6);
}

#[test]
fn configs_without_the_new_field_keep_the_sentence_channel() {
    let mut v = serde_json::to_value(ResidualEncoderConfig::tiny()).unwrap();
    v.as_object_mut().unwrap().remove("sentence_channel");
    let cfg: ResidualEncoderConfig = serde_json::from_value(v).unwrap();
    assert!(cfg.sentence_channel);
}

#[test]
fn wrong_shapes_are_errors_naming_the_argument() {
    let cfg = ResidualEncoderConfig::tiny();
    let (_vm, enc) = build(&cfg);
    let dev = Device::Cpu;
    let (img, s) = inputs(&cfg, 2);
    let small = Tensor::zeros((2, 3, 16, 16), DType::F32, &dev).unwrap();
    match enc.encode_t(&small, &s, None) {
        Err(Error::Shape { what: "image", .. }) => {}
        other => panic!("{other:?}"),
    }
    let s3 = Tensor::zeros((3, cfg.sentence_dim), DType::F32, &dev).unwrap();
    match enc.encode_t(&img, &s3, None) {
        Err(Error::Shape {
            what: "sentence", ..
        }) => {}
        other => panic!("{other:?}"),
    }
    let mut bad = cfg.clone();
    bad.channels.clear();
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
    assert!(matches!(
        ResidualEncoder::new(&bad, vb),
        Err(Error::InvalidConfig {
            field: "channels",
            ..
        })
    ));
}

#[test]
fn normalized_u8_images_feed_the_encoder() {
    let cfg = ResidualEncoderConfig::tiny();
    let (_vm, enc) = build(&cfg);
    let n = cfg.image_height * cfg.image_width * 3;
    let a: Vec<u8> = (0..n).map(|i| (i * 7 % 256) as u8).collect();
    let b: Vec<u8> = (0..n).map(|i| (i * 13 % 256) as u8).collect();
    let img = normalize_batch_hwc_u8(
        &[&a, &b],
        cfg.image_height,
        cfg.image_width,
        3,
        &Normalization::SignedUnit,
        &Device::Cpu,
    )
    .unwrap();
    let (lo, hi) = (
        img.min_all().unwrap().to_scalar::<f32>().unwrap(),
        img.max_all().unwrap().to_scalar::<f32>().unwrap(),
    );
    assert!((-1.0..=1.0).contains(&lo) && (-1.0..=1.0).contains(&hi));
    let s = Tensor::zeros((2, cfg.sentence_dim), DType::F32, &Device::Cpu).unwrap();
    assert_eq!(
        enc.encode_t(&img, &s, None).unwrap().dims(),
        &[2, cfg.out_dim]
    );
}

#[test]
fn parameter_count_is_what_new_creates() {
    let mut variants: Vec<ResidualEncoderConfig> = ["tiny", "quick", "paper"]
        .iter()
        .map(|n| ResidualEncoderConfig::preset(n).unwrap())
        .collect();
    for pooling in [
        Pooling::Flatten,
        Pooling::GlobalAvg,
        Pooling::SpatialSoftmax,
    ] {
        for (film, sentence_channel) in [(false, true), (true, true), (true, false), (false, false)]
        {
            let mut cfg = ResidualEncoderConfig::tiny();
            (cfg.pooling, cfg.film, cfg.sentence_channel) = (pooling, film, sentence_channel);
            (cfg.image_height, cfg.image_width, cfg.channels) = (21, 34, vec![3, 5]);
            variants.push(cfg);
        }
    }
    for cfg in variants {
        let (vm, _enc) = build(&cfg);
        let built: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum();
        assert_eq!(cfg.parameter_count(), built as f64, "{cfg:?}");
    }
    // Hostile sizes stay finite numbers instead of overflowing.
    let mut huge = ResidualEncoderConfig::tiny();
    (huge.image_height, huge.image_width, huge.out_dim) = (usize::MAX, usize::MAX, usize::MAX);
    assert!(huge.parameter_count().is_finite() && huge.parameter_count() > 1e50);
}
