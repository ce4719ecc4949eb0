//! `Dmp::rollout_mse` (the fused rollout + trajectory MSE) against the unfused
//! `rollout` + `trajectory_mse`, and its gradients against central finite differences.

use candle_core::{DType, Device, Tensor, Var};
use mpn_dmp::{trajectory_mse, Dmp, DmpConfig, DmpError, DmpParams};

use crate::{dmp, lcg, random_params, rel_err};

fn scalar(t: &Tensor) -> f64 {
    t.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap()
}

fn target(b: usize, t: usize, d: usize, seed: u64, dtype: DType) -> Tensor {
    Tensor::from_vec(lcg(seed, b * t * d), (b, t, d), &Device::Cpu)
        .unwrap()
        .to_dtype(dtype)
        .unwrap()
}

/// Parameters whose three tensors are all variables.
fn var_params(p: &DmpParams) -> ([Var; 3], DmpParams) {
    let vars = [
        Var::from_tensor(&p.y0).unwrap(),
        Var::from_tensor(&p.goal).unwrap(),
        Var::from_tensor(&p.weights).unwrap(),
    ];
    let q = DmpParams::new(
        vars[0].as_tensor().clone(),
        vars[1].as_tensor().clone(),
        vars[2].as_tensor().clone(),
    );
    (vars, q)
}

#[test]
fn value_equals_rollout_then_trajectory_mse() {
    for dtype in [DType::F32, DType::F64] {
        // D = 5…8 take the fixed-size residual kernels, the others the general one; odd T
        // leave a partial chunk of steps; 40 × 7 × 400 spans several blocks.
        for (b, d, k, t) in [
            (1, 1, 1, 40),
            (3, 2, 5, 40),
            (17, 7, 25, 100),
            (5, 5, 4, 37),
            (6, 6, 3, 41),
            (4, 8, 5, 30),
            (3, 9, 2, 21),
            (40, 7, 25, 400),
        ] {
            let m = dmp(DmpConfig::new(d, k, t, 1.0 / t as f64), dtype);
            let p = random_params(&m, b, 11, 30.0, dtype);
            let y = target(b, t, d, 12, dtype);
            let w: Vec<f64> = (0..d).map(|i| 0.25 + i as f64).collect();
            for weights in [None, Some(w.as_slice())] {
                let fused = scalar(&m.rollout_mse(&p, &y, weights).unwrap());
                let plain = scalar(&trajectory_mse(&m.rollout(&p).unwrap(), &y, weights).unwrap());
                let tol = if dtype == DType::F32 { 1e-6 } else { 1e-12 };
                assert!(
                    (fused - plain).abs() <= tol * plain.abs().max(1.0),
                    "{dtype:?} {b}x{d}x{k}x{t} {weights:?}: fused {fused} vs unfused {plain}"
                );
                assert!(fused > 0.0, "the loss of random parameters is positive");
            }
        }
    }
}

#[test]
fn gradients_equal_the_unfused_path() {
    // D = 5…8 take the fixed-size kernels, D = 3 the general one; 40 × 7 × 400 spans
    // several blocks.
    for (dtype, (b, d, k, t)) in [
        (DType::F32, (5, 3, 8, 60)),
        (DType::F64, (5, 3, 8, 60)),
        (DType::F32, (4, 7, 6, 50)),
        (DType::F64, (4, 7, 6, 50)),
        (DType::F32, (3, 5, 4, 33)),
        (DType::F64, (3, 8, 4, 33)),
        (DType::F32, (40, 7, 25, 400)),
    ] {
        let m = dmp(DmpConfig::new(d, k, t, 1.0 / t as f64), dtype);
        let (vars, p) = var_params(&random_params(&m, b, 21, 40.0, dtype));
        let y = target(b, t, d, 22, dtype);
        let w: Vec<f64> = (0..d).map(|i| [1.0, 0.5, 2.0][i % 3]).collect();
        // A non-unit upstream gradient and a second term on the same variables, so the
        // fused gradients must be scaled and accumulated like any other.
        let extra = |q: &DmpParams| (q.goal.sqr().unwrap().sum_all().unwrap() * 0.1).unwrap();
        let fused = ((m.rollout_mse(&p, &y, Some(&w)).unwrap() * 3.0).unwrap() + extra(&p))
            .unwrap()
            .backward()
            .unwrap();
        let plain = ((trajectory_mse(&m.rollout(&p).unwrap(), &y, Some(&w)).unwrap() * 3.0)
            .unwrap()
            + extra(&p))
        .unwrap()
        .backward()
        .unwrap();
        for (i, v) in vars.iter().enumerate() {
            let gf = fused.get(v.as_tensor()).expect("fused gradient");
            let gp = plain.get(v.as_tensor()).expect("unfused gradient");
            assert_eq!(gf.dims(), v.dims());
            let e = rel_err(gf, gp);
            let tol = if dtype == DType::F32 { 1e-5 } else { 1e-12 };
            assert!(e < tol, "{dtype:?} input {i}: relative error {e:e}");
        }
    }
}

#[test]
fn results_are_the_same_bits_on_every_call() {
    // Several blocks, run on however many threads candle has.
    let m = dmp(DmpConfig::new(7, 25, 400, 1.0 / 400.0), DType::F32);
    let (vars, p) = var_params(&random_params(&m, 40, 61, 40.0, DType::F32));
    let y = target(40, 400, 7, 62, DType::F32);
    let run = || {
        let loss = m
            .rollout_mse(&p, &y, Some(&[1.0, 2.0, 0.5, 1.0, 1.0, 3.0, 1.0]))
            .unwrap();
        let grads = loss.backward().unwrap();
        let mut bits = vec![(scalar(&loss) as f32).to_bits()];
        for v in &vars {
            let g = grads.get(v.as_tensor()).unwrap().flatten_all().unwrap();
            bits.extend(g.to_vec1::<f32>().unwrap().iter().map(|x| x.to_bits()));
        }
        bits
    };
    let first = run();
    for _ in 0..3 {
        assert!(run() == first, "a repeated call changed some bits");
    }
}

#[test]
fn without_gradients_the_loss_is_the_same() {
    // No input tracks a gradient: the op skips the backward product, not the loss.
    let m = dmp(DmpConfig::new(7, 8, 90, 1.0 / 90.0), DType::F32);
    let p = random_params(&m, 20, 81, 20.0, DType::F32);
    let (_, q) = var_params(&p);
    let y = target(20, 90, 7, 82, DType::F32);
    let plain = scalar(&m.rollout_mse(&p, &y, None).unwrap());
    let tracked = scalar(&m.rollout_mse(&q, &y, None).unwrap());
    assert_eq!(plain.to_bits(), tracked.to_bits());
}

#[test]
fn gemm_limit_runs_and_rejects_an_empty_batch() {
    let m = dmp(DmpConfig::new(7, 5, 50, 0.02), DType::F64);
    for whole in [false, true] {
        m.rollout_mse_gemms(33, whole).unwrap();
    }
    assert!(matches!(
        m.rollout_mse_gemms(0, false),
        Err(DmpError::Shape { what: "batch", .. })
    ));
}

#[test]
fn loss_sums_long_trajectories_accurately_in_f32() {
    // The loss reduces T = 2000 squares per row in f32 (in two accumulators) before f64:
    // compare with the same f32 trajectory reduced entirely in f64.
    let (b, d, k, t) = (3, 7, 10, 2000);
    let m = dmp(DmpConfig::new(d, k, t, 1.0 / t as f64), DType::F32);
    let p = random_params(&m, b, 71, 30.0, DType::F32);
    let y = target(b, t, d, 72, DType::F32);
    let traj = m.rollout(&p).unwrap().to_dtype(DType::F64).unwrap();
    let reference = scalar(
        &(traj - y.to_dtype(DType::F64).unwrap())
            .unwrap()
            .sqr()
            .unwrap()
            .mean_all()
            .unwrap(),
    );
    let fused = scalar(&m.rollout_mse(&p, &y, None).unwrap());
    let e = (fused - reference).abs() / reference;
    assert!(
        e < 1e-6,
        "fused f32 {fused} vs f64-reduced {reference}: {e:e}"
    );
}

#[test]
fn gradients_match_central_differences() {
    let (b, d, k, t) = (3, 2, 6, 60);
    let m = Dmp::new(
        DmpConfig::new(d, k, t, 1.0 / t as f64),
        &Device::Cpu,
        DType::F64,
    )
    .unwrap();
    let base = random_params(&m, b, 31, 50.0, DType::F64);
    let (vars, p) = var_params(&base);
    let y = target(b, t, d, 32, DType::F64);
    let w = [0.7, 1.9];
    let grads = m.rollout_mse(&p, &y, Some(&w)).unwrap().backward().unwrap();
    for (vi, var) in vars.iter().enumerate() {
        let analytic = grads
            .get(var.as_tensor())
            .expect("gradient present")
            .flatten_all()
            .unwrap()
            .to_vec1::<f64>()
            .unwrap();
        let flat = var
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f64>()
            .unwrap();
        let eps = 1e-6;
        for i in 0..flat.len() {
            let eval = |delta: f64| {
                let mut v = flat.clone();
                v[i] += delta;
                let x = Tensor::from_vec(v, var.dims(), &Device::Cpu).unwrap();
                let mut q = base.clone();
                match vi {
                    0 => q.y0 = x,
                    1 => q.goal = x,
                    _ => q.weights = x,
                }
                scalar(&m.rollout_mse(&q, &y, Some(&w)).unwrap())
            };
            let numeric = (eval(eps) - eval(-eps)) / (2.0 * eps);
            assert!(
                (analytic[i] - numeric).abs() < 1e-6 * (1.0 + numeric.abs()),
                "input {vi} index {i}: fused backward {} vs finite difference {numeric}",
                analytic[i]
            );
        }
    }
}

#[test]
fn constant_inputs_get_no_gradient_and_backward_can_repeat() {
    let m = dmp(DmpConfig::new(2, 4, 30, 1.0 / 30.0), DType::F32);
    let p = random_params(&m, 4, 41, 10.0, DType::F32);
    let goal = Var::from_tensor(&p.goal).unwrap();
    let q = DmpParams::new(p.y0.clone(), goal.as_tensor().clone(), p.weights.clone());
    let loss = m
        .rollout_mse(&q, &target(4, 30, 2, 42, DType::F32), None)
        .unwrap();
    let first = loss.backward().unwrap();
    let second = loss.backward().unwrap();
    assert!(first.get(&q.y0).is_none() && first.get(&q.weights).is_none());
    let (g1, g2) = (
        first.get(goal.as_tensor()).unwrap(),
        second.get(goal.as_tensor()).unwrap(),
    );
    assert_eq!(rel_err(g1, g2), 0.0);
    assert!(scalar(&g1.abs().unwrap().sum_all().unwrap()) > 0.0);
}

#[test]
fn bad_input_is_a_typed_error() {
    let m = dmp(DmpConfig::new(3, 4, 20, 0.05), DType::F32);
    let p = random_params(&m, 2, 51, 1.0, DType::F32);
    let good = target(2, 20, 3, 52, DType::F32);
    for bad in [
        target(2, 19, 3, 52, DType::F32),
        target(3, 20, 3, 52, DType::F32),
        target(2, 20, 2, 52, DType::F32),
    ] {
        assert!(matches!(
            m.rollout_mse(&p, &bad, None),
            Err(DmpError::Shape { what: "target", .. })
        ));
    }
    assert!(matches!(
        m.rollout_mse(&p, &good, Some(&[1.0, 2.0])),
        Err(DmpError::Shape {
            what: "dof_weights",
            ..
        })
    ));
    let f64_params = random_params(&m, 2, 51, 1.0, DType::F64);
    assert!(matches!(
        m.rollout_mse(&f64_params, &good, None),
        Err(DmpError::DType { what: "y0", .. })
    ));
    let nan = DmpParams::new(
        p.y0.clone(),
        (p.goal.clone() / 0.0).unwrap(),
        p.weights.clone(),
    );
    assert!(matches!(
        m.rollout_mse(&nan, &good, None),
        Err(DmpError::NonFinite { .. })
    ));
    let wrong_w = DmpParams::new(
        p.y0.clone(),
        p.goal.clone(),
        p.weights.narrow(2, 0, 3).unwrap(),
    );
    assert!(matches!(
        m.rollout_mse(&wrong_w, &good, None),
        Err(DmpError::Shape {
            what: "weights",
            ..
        })
    ));
}
