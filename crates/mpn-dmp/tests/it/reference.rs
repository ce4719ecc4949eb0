//! The operator against the step-wise integrator and against an independent f64 reference
//! written without candle.

use candle_core::DType;
use mpn_dmp::DmpConfig;

use crate::{dmp, random_params, rel_err};

/// Ijspeert 2013 DMP integrated with semi-implicit Euler, written from the formulation in the
/// README with plain f64 loops: its own phase, basis and normalization.
fn reference_rollout(cfg: &DmpConfig, y0: f64, g: f64, w: &[f64]) -> Vec<f64> {
    let k = w.len();
    let c: Vec<f64> = (0..k)
        .map(|i| (-cfg.alpha_x * i as f64 / (k - 1) as f64).exp())
        .collect();
    let h: Vec<f64> = (0..k)
        .map(|i| {
            let gap = if i + 1 < k {
                c[i] - c[i + 1]
            } else {
                c[i - 1] - c[i]
            };
            1.0 / (2.0 * (cfg.overlap * gap).powi(2))
        })
        .collect();
    let (mut y, mut z) = (y0, 0.0);
    let mut out = Vec::new();
    for n in 0..cfg.steps {
        out.push(y);
        let t = n as f64 * cfg.dt;
        let x = (-cfg.alpha_x * t / cfg.tau).exp();
        let psi: Vec<f64> = (0..k).map(|i| (-h[i] * (x - c[i]).powi(2)).exp()).collect();
        let f = x * (g - y0) * psi.iter().zip(w).map(|(p, w)| p * w).sum::<f64>()
            / psi.iter().sum::<f64>();
        let zd = (cfg.alpha_z * (cfg.beta_z * (g - y) - z) + f) / cfg.tau;
        z += zd * cfg.dt;
        y += z / cfg.tau * cfg.dt;
    }
    out
}

#[test]
fn operator_equals_stepwise_f32() {
    for (seed, steps, basis) in [(1u64, 400, 25), (2, 50, 3), (3, 123, 40)] {
        let cfg = DmpConfig::new(7, basis, steps, 1.0 / steps as f64);
        let d = dmp(cfg, DType::F32);
        let p = random_params(&d, 9, seed, 300.0, DType::F32);
        let op = d.rollout_with_velocity(&p).unwrap();
        let sw = d.rollout_stepwise(&p).unwrap();
        let e = rel_err(&op.positions, &sw.positions);
        assert!(
            e <= 1e-5,
            "positions: relative error {e:e} (T={steps}, K={basis})"
        );
        let ev = rel_err(
            op.velocities.as_ref().unwrap(),
            sw.velocities.as_ref().unwrap(),
        );
        assert!(ev <= 1e-5, "velocities: relative error {ev:e}");
    }
}

#[test]
fn operator_agrees_with_independent_f64_reference() {
    let cfg = DmpConfig::new(3, 25, 400, 1.0 / 400.0);
    let d = dmp(cfg.clone(), DType::F64);
    let p = random_params(&d, 4, 11, 500.0, DType::F64);
    let y = d.rollout(&p).unwrap().to_vec3::<f64>().unwrap();
    let y0 = p.y0.to_vec2::<f64>().unwrap();
    let g = p.goal.to_vec2::<f64>().unwrap();
    let w = p.weights.to_vec3::<f64>().unwrap();
    for b in 0..4 {
        for j in 0..3 {
            let r = reference_rollout(&cfg, y0[b][j], g[b][j], &w[b][j]);
            let scale = r.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            for (n, rv) in r.iter().enumerate() {
                let e = (y[b][n][j] - rv).abs() / scale;
                assert!(e < 1e-10, "b={b} dof={j} n={n}: {} vs {rv}", y[b][n][j]);
            }
        }
    }
}
