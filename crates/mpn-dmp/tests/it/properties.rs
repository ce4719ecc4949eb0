//! Behavioural properties of rollouts and fits.

use candle_core::{DType, Device, Tensor};
use mpn_dmp::{DmpConfig, DmpParams};
use proptest::prelude::*;

use crate::{dmp, random_params};

#[test]
fn zero_weights_converge_to_goal_by_twice_the_duration() {
    let cfg = DmpConfig::new(7, 25, 400, 1.0 / 400.0);
    let long = dmp(cfg.with_steps(800), DType::F64);
    let mut p = random_params(&long, 16, 3, 0.0, DType::F64);
    p.weights = p.weights.zeros_like().unwrap();
    let y = long.rollout(&p).unwrap();
    let last = y.narrow(1, 799, 1).unwrap().squeeze(1).unwrap();
    let err = (last - &p.goal).unwrap().abs().unwrap().max_all().unwrap();
    let err = err.to_scalar::<f64>().unwrap();
    assert!(err < 1e-3, "|y(2T) - g| = {err}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    #[test]
    fn affine_equivariance(s in prop_oneof![-3.0f64..-0.1, 0.1f64..3.0], c in -2.0f64..2.0, seed in 0u64..1000) {
        let d = dmp(DmpConfig::new(3, 8, 80, 0.0125), DType::F64);
        let p = random_params(&d, 2, seed, 100.0, DType::F64);
        let y = d.rollout(&p).unwrap();
        let q = DmpParams::new(
            p.y0.affine(s, c).unwrap(),
            p.goal.affine(s, c).unwrap(),
            p.weights.clone(),
        );
        let yq = d.rollout(&q).unwrap();
        let expect = y.affine(s, c).unwrap();
        let e = crate::rel_err(&yq, &expect);
        prop_assert!(e < 1e-10, "relative error {}", e);
    }
}

/// Smooth demos from rest to rest: minimum-jerk reaches plus a sine under a sin(πs) window
/// (a DMP starts at rest, so the demo must too), per DOF, (B, T, D).
fn smooth_demos(b: usize, t: usize, d: usize) -> (Tensor, Vec<f64>) {
    let mut v = Vec::with_capacity(b * t * d);
    let mut ranges = vec![(f64::INFINITY, f64::NEG_INFINITY); b * d];
    for bi in 0..b {
        for n in 0..t {
            let s = n as f64 / (t - 1) as f64;
            let mj = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
            for j in 0..d {
                let (start, end) = (0.3 * j as f64 - 0.5, 1.0 - 0.4 * bi as f64 + 0.1 * j as f64);
                let amp = 0.2 + 0.05 * (bi + j) as f64;
                let freq = 1.0 + ((bi + j) % 3) as f64;
                let y = start
                    + (end - start) * mj
                    + amp
                        * (std::f64::consts::PI * freq * s).sin()
                        * (std::f64::consts::PI * s).sin();
                let r = &mut ranges[bi * d + j];
                *r = (r.0.min(y), r.1.max(y));
                v.push(y);
            }
        }
    }
    let ranges = ranges.into_iter().map(|(lo, hi)| hi - lo).collect();
    (
        Tensor::from_vec(v, (b, t, d), &Device::Cpu).unwrap(),
        ranges,
    )
}

#[test]
fn fit_then_rollout_reproduces_smooth_demos_within_one_percent() {
    for dtype in [DType::F64, DType::F32] {
        let (b, t, d) = (4, 400, 7);
        let dm = dmp(DmpConfig::new(d, 25, t, 1.0 / t as f64), dtype);
        let (demo, ranges) = smooth_demos(b, t, d);
        let demo = demo.to_dtype(dtype).unwrap();
        let p = dm.fit(&demo, 1e-8).unwrap();
        let y = dm.rollout(&p).unwrap().to_dtype(DType::F64).unwrap();
        let err = (y - demo.to_dtype(DType::F64).unwrap())
            .unwrap()
            .abs()
            .unwrap();
        let err = err.max(1).unwrap().to_vec2::<f64>().unwrap(); // (B, D)
        for bi in 0..b {
            for j in 0..d {
                let rel = err[bi][j] / ranges[bi * d + j];
                assert!(
                    rel < 0.01,
                    "{dtype:?} demo {bi} dof {j}: max error {:.3} % of range",
                    rel * 100.0
                );
            }
        }
    }
}

#[test]
fn changing_the_goal_after_fitting_lands_on_the_new_goal() {
    let (t, d) = (400, 7);
    let cfg = DmpConfig::new(d, 25, t, 1.0 / t as f64);
    let dm = dmp(cfg.clone(), DType::F64);
    let (demo, _) = smooth_demos(2, t, d);
    let p = dm.fit(&demo, 1e-8).unwrap();
    let new_goal = p.goal.affine(1.0, 0.75).unwrap();
    let q = DmpParams::new(p.y0.clone(), new_goal.clone(), p.weights.clone());
    let span = (&new_goal - &p.y0).unwrap().abs().unwrap();
    // At the nominal end: as close as the fit itself (1 % of the motion).
    let y_t = dm
        .rollout(&q)
        .unwrap()
        .narrow(1, t - 1, 1)
        .unwrap()
        .squeeze(1)
        .unwrap();
    let rel = ((y_t - &new_goal).unwrap().abs().unwrap() / &span).unwrap();
    let rel = rel.max_all().unwrap().to_scalar::<f64>().unwrap();
    assert!(rel < 0.01, "at T: {:.4} % of the motion", rel * 100.0);
    // After the nominal duration the phase keeps decaying (x(2τ) = 1e-4, x(3τ) = 1e-6) and
    // with it the forcing term: the new goal is reached to 2e-3 of the motion by 2T and
    // to 1e-4 by 3T.
    for (mult, tol) in [(2, 2e-3), (3, 1e-4)] {
        let long = dmp(cfg.with_steps(mult * t), DType::F64);
        let y_end = long
            .rollout(&q)
            .unwrap()
            .narrow(1, mult * t - 1, 1)
            .unwrap()
            .squeeze(1)
            .unwrap();
        let rel = ((y_end - &new_goal).unwrap().abs().unwrap() / &span).unwrap();
        let rel = rel.max_all().unwrap().to_scalar::<f64>().unwrap();
        assert!(rel < tol, "at {mult}T: {rel:e} of the motion");
    }
}

#[test]
fn fit_ignores_dofs_that_end_where_they_start() {
    let t = 100;
    let dm = dmp(DmpConfig::new(1, 10, t, 0.01), DType::F64);
    let v: Vec<f64> = (0..t)
        .map(|n| 0.3 * (std::f64::consts::PI * n as f64 / (t - 1) as f64).sin())
        .collect();
    let demo = Tensor::from_vec(v, (1, t, 1), &Device::Cpu).unwrap();
    let p = dm.fit(&demo, 1e-8).unwrap();
    let w = p
        .weights
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f64>()
        .unwrap();
    assert_eq!(w, 0.0, "degenerate DOF must get zero weights");
    let y = dm.rollout(&p).unwrap();
    assert!(
        y.abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f64>()
            .unwrap()
            < 1e-9
    );
}

#[test]
fn basis_and_phase_are_exposed_and_consistent() {
    let d = dmp(DmpConfig::new(1, 5, 101, 0.01), DType::F32);
    assert_eq!(d.centres().len(), 5);
    assert!((d.centres()[0] - 1.0).abs() < 1e-12);
    assert!((d.centres()[4] - 0.01).abs() < 1e-12);
    assert!(d.widths().iter().all(|h| h.is_finite() && *h > 0.0));
    assert!(d.phase().windows(2).all(|w| w[1] < w[0]));
}
