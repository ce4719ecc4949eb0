//! The n-gram CNN: shapes, gradients, frozen embeddings, dropout, errors.

use crate::{glove, tokenizer};
use candle_core::{DType, Device, ModuleT, Tensor};
use candle_nn::{VarBuilder, VarMap};
use mpn_lang::{Error, NgramCnn, NgramCnnConfig, SentenceEncoder};
use mpn_nn::DropoutRng;

/// A preset on this test's plain GloVe tokenizer (50-d vectors, `l_s` 15) instead of the
/// presets' grounded 62-d vectors and `l_s` 32.
fn plain(mut cfg: NgramCnnConfig) -> NgramCnnConfig {
    cfg.embedding_dim = 50;
    cfg.sentence_len = tokenizer().sentence_len();
    cfg
}

fn build(cfg: &NgramCnnConfig) -> (VarMap, NgramCnn) {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let emb = tokenizer().embedding_matrix(glove(), &Device::Cpu).unwrap();
    let enc = NgramCnn::new(cfg, emb, vb).unwrap();
    mpn_nn::seed_init(&vm, 1).unwrap();
    (vm, enc)
}

fn ids(sentences: &[&str]) -> Tensor {
    tokenizer()
        .encode_batch_tensor(sentences, &Device::Cpu)
        .unwrap()
        .0
}

const SENTENCES: [&str; 3] = [
    "put the red cube into the small bowl",
    "drop it in the green basin",
    "",
];

#[test]
fn shapes_for_every_preset() {
    for name in ["tiny", "quick", "paper"] {
        let cfg = plain(NgramCnnConfig::preset(name).unwrap());
        let (_vm, enc) = build(&cfg);
        let x = ids(&SENTENCES);
        assert_eq!(enc.sentence_matrix(&x).unwrap().dims(), &[3, 15, 50]);
        assert_eq!(enc.features(&x).unwrap().dims(), &[3, cfg.pooled_dim()]);
        let e = enc.encode_t(&x, None).unwrap();
        assert_eq!(e.dims(), &[3, cfg.out_dim]);
        assert_eq!(enc.dim(), cfg.out_dim);
        assert_eq!(enc.forward_t(&x, false).unwrap().dims(), e.dims());
    }
}

#[test]
fn every_parameter_gets_a_gradient_and_the_embeddings_none() {
    let cfg = plain(NgramCnnConfig::tiny());
    let (vm, enc) = build(&cfg);
    let x = ids(&SENTENCES);
    let rng = DropoutRng::new(0);
    let e = enc.encode_t(&x, Some(&rng)).unwrap();
    let grads = e.sqr().unwrap().mean_all().unwrap().backward().unwrap();
    let data = vm.data().lock().unwrap();
    assert_eq!(
        data.len(),
        2 * cfg.widths.len() + 2,
        "embeddings are not variables"
    );
    for (name, var) in data.iter() {
        let g = grads
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("no grad for {name}"));
        let norm = g
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(norm > 0.0 && norm.is_finite(), "{name}: {norm}");
    }
    assert!(
        grads.get(enc.embeddings()).is_none(),
        "embeddings must stay frozen"
    );
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    assert_eq!(
        names,
        [
            "ngram1.bias",
            "ngram1.weight",
            "ngram2.bias",
            "ngram2.weight",
            "ngram3.bias",
            "ngram3.weight",
            "ngram4.bias",
            "ngram4.weight",
            "proj.bias",
            "proj.weight"
        ]
    );
    assert_eq!(
        data["ngram3.weight"].as_tensor().dims(),
        &[cfg.filters, 3, 50]
    );
}

#[test]
fn dropout_only_in_training_and_sentences_differ() {
    let mut cfg = plain(NgramCnnConfig::tiny());
    cfg.dropout = 0.5;
    let (_vm, enc) = build(&cfg);
    let x = ids(&SENTENCES);
    let diff = |a: &Tensor, b: &Tensor| {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    };
    let a = enc.encode_t(&x, None).unwrap();
    assert_eq!(diff(&a, &enc.encode_t(&x, None).unwrap()), 0.0);
    let rng = DropoutRng::new(5);
    let t = enc.encode_t(&x, Some(&rng)).unwrap();
    assert!(diff(&a, &t) > 0.0);
    // The masks come from the caller's stream: the same seed gives the same output.
    assert!(diff(&t, &enc.encode_t(&x, Some(&rng)).unwrap()) > 0.0);
    rng.reseed(5);
    assert_eq!(diff(&t, &enc.encode_t(&x, Some(&rng)).unwrap()), 0.0);
    let rows = a.to_vec2::<f32>().unwrap();
    assert_ne!(rows[0], rows[1]);
}

#[test]
fn bad_ids_are_errors() {
    let (_vm, enc) = build(&plain(NgramCnnConfig::tiny()));
    let short = Tensor::zeros((2, 10), DType::U32, &Device::Cpu).unwrap();
    assert!(matches!(
        enc.encode_t(&short, None),
        Err(Error::Shape { what: "ids", .. })
    ));
    let floats = Tensor::zeros((2, 15), DType::F32, &Device::Cpu).unwrap();
    assert!(matches!(
        enc.encode_t(&floats, None),
        Err(Error::Shape { .. })
    ));
    let big = Tensor::full(u32::MAX, (1, 15), &Device::Cpu).unwrap();
    assert!(matches!(
        enc.encode_t(&big, None),
        Err(Error::TokenId { .. })
    ));
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let wrong = Tensor::zeros((10, 7), DType::F32, &Device::Cpu).unwrap();
    assert!(matches!(
        NgramCnn::new(&plain(NgramCnnConfig::tiny()), wrong, vb),
        Err(Error::Shape {
            what: "embeddings",
            ..
        })
    ));
}

#[test]
fn parameter_count_is_what_new_creates() {
    let mut odd = plain(NgramCnnConfig::tiny());
    (odd.widths, odd.filters, odd.out_dim) = (vec![5, 2], 3, 7);
    for cfg in ["tiny", "quick", "paper"]
        .map(|n| plain(NgramCnnConfig::preset(n).unwrap()))
        .into_iter()
        .chain([odd])
    {
        let (vm, _enc) = build(&cfg);
        let built: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum();
        assert_eq!(cfg.parameter_count(), built as f64, "{cfg:?}");
    }
    // Hostile sizes stay finite numbers instead of overflowing.
    let mut huge = plain(NgramCnnConfig::tiny());
    (huge.filters, huge.out_dim) = (usize::MAX, usize::MAX);
    assert!(huge.parameter_count() > 1e38);
}
