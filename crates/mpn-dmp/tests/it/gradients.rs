//! Autograd gradients against central finite differences, in f64.

use candle_core::{DType, Device, Tensor, Var};
use mpn_dmp::{Dmp, DmpConfig, DmpParams};

use crate::{lcg, random_params};

/// A loss that weighs every sample differently, so no gradient can cancel by symmetry.
fn loss(dmp: &Dmp, p: &DmpParams, stepwise: bool, probe: &Tensor) -> Tensor {
    let y = if stepwise {
        dmp.rollout_stepwise(p).unwrap().positions
    } else {
        dmp.rollout(p).unwrap()
    };
    (y.sqr().unwrap() * probe).unwrap().sum_all().unwrap()
}

fn check_grads(stepwise: bool) {
    let cfg = DmpConfig::new(2, 6, 60, 1.0 / 60.0);
    let dmp = Dmp::new(cfg, &Device::Cpu, DType::F64).unwrap();
    let base = random_params(&dmp, 3, 5, 50.0, DType::F64);
    let probe = Tensor::from_vec(lcg(9, 3 * 60 * 2), (3, 60, 2), &Device::Cpu).unwrap();
    let vars = [
        Var::from_tensor(&base.y0).unwrap(),
        Var::from_tensor(&base.goal).unwrap(),
        Var::from_tensor(&base.weights).unwrap(),
    ];
    let p = DmpParams::new(
        vars[0].as_tensor().clone(),
        vars[1].as_tensor().clone(),
        vars[2].as_tensor().clone(),
    );
    let grads = loss(&dmp, &p, stepwise, &probe).backward().unwrap();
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
                let t = Tensor::from_vec(v, var.as_tensor().dims(), &Device::Cpu).unwrap();
                let mut q = p.clone();
                match vi {
                    0 => q.y0 = t,
                    1 => q.goal = t,
                    _ => q.weights = t,
                }
                loss(&dmp, &q, stepwise, &probe).to_scalar::<f64>().unwrap()
            };
            let numeric = (eval(eps) - eval(-eps)) / (2.0 * eps);
            let tol = 1e-6 * (1.0 + numeric.abs());
            assert!(
                (analytic[i] - numeric).abs() < tol,
                "param {vi} index {i}: autograd {} vs finite difference {numeric}",
                analytic[i]
            );
        }
    }
}

#[test]
fn operator_gradients_match_finite_differences() {
    check_grads(false);
}

#[test]
fn stepwise_gradients_match_finite_differences() {
    check_grads(true);
}
