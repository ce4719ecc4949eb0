//! Bad input gives a typed error naming what is wrong, never a panic.

use candle_core::{DType, Device, Tensor};
use mpn_dmp::{Dmp, DmpConfig, DmpError, DmpParams};

use crate::{dmp, random_params};

#[test]
fn invalid_configs_name_the_field() {
    let cases = [
        (DmpConfig::new(0, 5, 10, 0.1), "dofs"),
        (DmpConfig::new(1, 0, 10, 0.1), "basis"),
        (DmpConfig::new(1, 5, 0, 0.1), "steps"),
        (DmpConfig::new(1, 5, 1, 0.1), "steps"),
        (
            DmpConfig {
                alpha_z: f64::NAN,
                ..DmpConfig::new(1, 5, 50, 0.02)
            },
            "alpha_z",
        ),
        (
            DmpConfig {
                tau: -1.0,
                ..DmpConfig::new(1, 5, 50, 0.02)
            },
            "tau",
        ),
        (DmpConfig::new(1, 5, 10, 0.0), "dt"),
        (
            DmpConfig {
                dt: 0.5,
                ..DmpConfig::new(1, 5, 50, 0.02)
            },
            "dt",
        ),
        (DmpConfig::new(1, 5, 3, 1.0), "dt"),
    ];
    for (cfg, field) in cases {
        match Dmp::new(cfg.clone(), &Device::Cpu, DType::F32) {
            Err(DmpError::InvalidConfig { field: f, .. }) => assert_eq!(f, field, "{cfg:?}"),
            other => panic!("{cfg:?}: expected InvalidConfig({field}), got {other:?}"),
        }
    }
    let e = Dmp::new(DmpConfig::new(1, 5, 50, 0.02), &Device::Cpu, DType::U8).unwrap_err();
    assert!(matches!(e, DmpError::DType { .. }), "{e}");
}

#[test]
fn mismatched_shapes_name_the_argument() {
    let d = dmp(DmpConfig::new(3, 4, 40, 0.025), DType::F32);
    let good = random_params(&d, 2, 1, 1.0, DType::F32);
    let z = |s: &[usize]| Tensor::zeros(s, DType::F32, &Device::Cpu).unwrap();
    let cases = [
        (
            DmpParams::new(z(&[2, 2]), good.goal.clone(), good.weights.clone()),
            "y0",
        ),
        (
            DmpParams::new(good.y0.clone(), z(&[3, 3]), good.weights.clone()),
            "goal",
        ),
        (
            DmpParams::new(good.y0.clone(), good.goal.clone(), z(&[2, 3, 5])),
            "weights",
        ),
        (
            DmpParams::new(good.y0.clone(), good.goal.clone(), z(&[2, 12])),
            "weights",
        ),
        (DmpParams::new(z(&[0, 3]), z(&[0, 3]), z(&[0, 3, 4])), "y0"),
    ];
    for (p, what) in cases {
        match d.rollout(&p) {
            Err(DmpError::Shape { what: w, .. }) => assert_eq!(w, what),
            other => panic!("expected Shape({what}), got {other:?}"),
        }
    }
    let wrong_dtype = DmpParams::new(
        good.y0.to_dtype(DType::F64).unwrap(),
        good.goal.clone(),
        good.weights.clone(),
    );
    assert!(matches!(
        d.rollout(&wrong_dtype),
        Err(DmpError::DType { what: "y0", .. })
    ));
    assert!(matches!(
        d.fit(&z(&[1, 39, 3]), 1e-8),
        Err(DmpError::Shape { what: "demo", .. })
    ));
    assert!(matches!(
        d.fit(&z(&[1, 40, 3]), f64::NAN),
        Err(DmpError::InvalidConfig { field: "ridge", .. })
    ));
}

#[test]
fn non_finite_params_are_rejected() {
    let d = dmp(DmpConfig::new(2, 3, 50, 0.02), DType::F32);
    for (what, bad) in [
        ("y0", f32::NAN),
        ("goal", f32::INFINITY),
        ("weights", f32::NEG_INFINITY),
    ] {
        let mut p = random_params(&d, 2, 1, 1.0, DType::F32);
        let poison = |t: &Tensor| {
            let mut v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            v[1] = bad;
            Tensor::from_vec(v, t.dims(), &Device::Cpu).unwrap()
        };
        match what {
            "y0" => p.y0 = poison(&p.y0),
            "goal" => p.goal = poison(&p.goal),
            _ => p.weights = poison(&p.weights),
        }
        for r in [
            d.rollout(&p).map(|_| ()),
            d.rollout_stepwise(&p).map(|_| ()),
        ] {
            match r {
                Err(DmpError::NonFinite { what: w }) => assert_eq!(w, what),
                other => panic!("expected NonFinite({what}), got {other:?}"),
            }
        }
    }
    let mut demo = vec![0.0f32; 100];
    demo[7] = f32::NAN;
    let demo = Tensor::from_vec(demo, (1, 50, 2), &Device::Cpu).unwrap();
    // A NaN inside the demo (not at its ends) must not silently give NaN weights either.
    let r = d.fit(&demo, 1e-8);
    assert!(
        matches!(r, Err(DmpError::NonFinite { what: "demo" })),
        "{r:?}"
    );
}
