//! MC-dropout sampling: batched passes equal passes over the stacked input.

use crate::train::config;
use mpn_nn::SeededNormal;

#[test]
fn stacked_mc_passes_equal_passes_over_the_stacked_input() {
    let mut normal = SeededNormal::new(31);
    // `goal_stacked_t` runs the sentence encoder once per observation when it has no
    // dropout; with the same dropout streams it must give the goals of `goal_t` on the
    // stacked input, with and without sentence-encoder dropout.
    use candle_core::{DType, Device, Tensor};
    use candle_nn::{VarBuilder, VarMap};
    use mpn_train::model::{Mpn, MpnInput};
    let dev = Device::Cpu;
    for language_dropout in ["0.0", "0.3"] {
        let o = format!("model.language.dropout={language_dropout}");
        let cfg = config(&[o.as_str()]).unwrap().model;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let (vocab, l_w) = (12, cfg.language.embedding_dim);
        let emb = normal.randn(0f32, 1., (vocab, l_w), &dev).unwrap();
        let mpn = Mpn::new(&cfg, emb, vb).unwrap();
        mpn_nn::seed_init(&vm, 4).unwrap();
        let (b, h, w) = (3, cfg.vision.image_height, cfg.vision.image_width);
        let l_s = cfg.language.sentence_len;
        let ids: Vec<u32> = (0..b * l_s).map(|i| (i * 7 % vocab) as u32).collect();
        let input = MpnInput {
            images: normal.randn(0f32, 1., (b, 3, h, w), &dev).unwrap(),
            tokens: Tensor::from_vec(ids, (b, l_s), &dev).unwrap(),
            start: Tensor::zeros((b, 7), DType::F32, &dev).unwrap(),
        };
        let passes = 4;
        let rows: Vec<u32> = (0..passes).flat_map(|_| 0..b as u32).collect();
        let rows = Tensor::from_vec(rows, passes * b, &dev).unwrap();
        let seeds: Vec<u64> = (0..(passes * b) as u64).map(|s| 100 + s).collect();
        mpn.reseed_groups(&seeds);
        let fast = mpn.goal_stacked_t(&input, &rows).unwrap();
        let stacked = MpnInput {
            images: input.images.index_select(&rows, 0).unwrap(),
            tokens: input.tokens.index_select(&rows, 0).unwrap(),
            start: input.start.index_select(&rows, 0).unwrap(),
        };
        mpn.reseed_groups(&seeds);
        let plain = mpn.goal_t(&stacked, true).unwrap();
        let diff = (&fast - &plain)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(diff <= 1e-6, "language dropout {language_dropout}: {diff}");
        // The passes really differ (dropout is on), so the comparison is not vacuous.
        let g = fast.to_vec2::<f32>().unwrap();
        assert_ne!(g[0], g[b], "pass 0 and pass 1 of observation 0");
    }
}
