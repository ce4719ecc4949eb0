//! The optimizer against candle-nn's AdamW, and exact resume from saved state.

use std::collections::BTreeMap;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::Optimizer;
use mpn_train::optim::{clip_grad_norm, AdamW, AdamWConfig};

fn quadratic_loss(w: &Var, target: &Tensor) -> Tensor {
    (w.as_tensor() - target)
        .unwrap()
        .sqr()
        .unwrap()
        .sum_all()
        .unwrap()
}

#[test]
fn adamw_matches_candle_nn_step_for_step() {
    let dev = Device::Cpu;
    let init = Tensor::new(&[[0.5f64, -1.0, 2.0], [0.1, 0.0, -0.3]], &dev).unwrap();
    let target = Tensor::new(&[[1.0f64, 1.0, -1.0], [0.0, 0.5, 0.5]], &dev).unwrap();
    let ours = Var::from_tensor(&init).unwrap();
    let theirs = Var::from_tensor(&init).unwrap();
    let cfg = AdamWConfig {
        weight_decay: 0.05,
        ..Default::default()
    };
    let mut opt = AdamW::new(
        &BTreeMap::from([("w".to_string(), ours.clone())]),
        cfg.clone(),
    )
    .unwrap();
    let mut reference = candle_nn::AdamW::new(
        vec![theirs.clone()],
        candle_nn::ParamsAdamW {
            lr: 0.01,
            beta1: cfg.beta1,
            beta2: cfg.beta2,
            eps: cfg.eps,
            weight_decay: cfg.weight_decay,
        },
    )
    .unwrap();
    for _ in 0..25 {
        opt.step(&quadratic_loss(&ours, &target).backward().unwrap(), 0.01)
            .unwrap();
        reference
            .backward_step(&quadratic_loss(&theirs, &target))
            .unwrap();
    }
    let diff = (ours.as_tensor() - theirs.as_tensor())
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap();
    assert!(diff.to_scalar::<f64>().unwrap() < 1e-12);
    assert_eq!(opt.step_count(), 25);
}

#[test]
fn resuming_from_saved_state_continues_exactly() {
    let dev = Device::Cpu;
    let target = Tensor::new(&[3.0f32, -2.0], &dev).unwrap();
    let run = |split: Option<usize>| -> Vec<f32> {
        let w = Var::from_tensor(&Tensor::new(&[0.0f32, 0.0], &dev).unwrap()).unwrap();
        let vars = BTreeMap::from([("w".to_string(), w.clone())]);
        let mut opt = AdamW::new(&vars, AdamWConfig::default()).unwrap();
        for i in 0..20 {
            if Some(i) == split {
                // Save, rebuild everything from the saved tensors, continue.
                let (state, step) = opt.state();
                let state: BTreeMap<String, Tensor> = state
                    .into_iter()
                    .map(|(k, t)| (k, t.copy().unwrap()))
                    .collect();
                let saved_w = w.as_tensor().copy().unwrap();
                w.set(&saved_w).unwrap();
                opt = AdamW::new(&vars, AdamWConfig::default()).unwrap();
                opt.load_state(&state, step, std::path::Path::new("state"))
                    .unwrap();
            }
            opt.step(&quadratic_loss(&w, &target).backward().unwrap(), 0.1)
                .unwrap();
        }
        w.as_tensor().to_vec1::<f32>().unwrap()
    };
    assert_eq!(run(None), run(Some(7)));
}

#[test]
fn missing_moments_are_reported_with_the_tensor_name() {
    let w = Var::zeros(3, DType::F32, &Device::Cpu).unwrap();
    let vars = BTreeMap::from([("layer.weight".to_string(), w)]);
    let mut opt = AdamW::new(&vars, AdamWConfig::default()).unwrap();
    let err = opt
        .load_state(
            &BTreeMap::new(),
            3,
            std::path::Path::new("optimizer.safetensors"),
        )
        .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("optimizer.safetensors") && msg.contains("m.layer.weight"),
        "{msg}"
    );
}

#[test]
fn clipping_bounds_the_global_norm() {
    let dev = Device::Cpu;
    let a = Var::from_tensor(&Tensor::new(&[1.0f32, 2.0], &dev).unwrap()).unwrap();
    let b = Var::from_tensor(&Tensor::new(&[2.0f32], &dev).unwrap()).unwrap();
    let loss = ((a.as_tensor().sum_all().unwrap() * 3.0).unwrap()
        + (b.as_tensor().sum_all().unwrap() * 4.0).unwrap())
    .unwrap();
    let mut grads = loss.backward().unwrap();
    let vars = BTreeMap::from([("a".to_string(), a.clone()), ("b".to_string(), b.clone())]);
    let norm = clip_grad_norm(&vars, &mut grads, 1.0).unwrap();
    assert!((norm - (9.0f64 + 9.0 + 16.0).sqrt()).abs() < 1e-5, "{norm}");
    let ga = grads
        .get(a.as_tensor())
        .unwrap()
        .sqr()
        .unwrap()
        .sum_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    let gb = grads
        .get(b.as_tensor())
        .unwrap()
        .sqr()
        .unwrap()
        .sum_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(((ga + gb).sqrt() - 1.0).abs() < 1e-5);
}
