//! The fused trajectory MSE against the same loss written with plain tensor ops.

use candle_core::{DType, Device, Tensor, Var};
use mpn_dmp::{trajectory_mse, DmpError};

use crate::lcg;

#[test]
fn fused_mse_matches_plain_ops_in_value_and_gradient() {
    for dtype in [DType::F32, DType::F64] {
        let dev = Device::Cpu;
        let shape = (3, 11, 4);
        let pred = Var::from_tensor(
            &Tensor::from_vec(lcg(1, 132), shape, &dev)
                .unwrap()
                .to_dtype(dtype)
                .unwrap(),
        )
        .unwrap();
        let target = Tensor::from_vec(lcg(2, 132), shape, &dev)
            .unwrap()
            .to_dtype(dtype)
            .unwrap();
        let w = [1.0, 0.5, 2.0, 0.0];
        let fused = trajectory_mse(pred.as_tensor(), &target, Some(&w)).unwrap();
        let wt = Tensor::new(&w, &dev).unwrap().to_dtype(dtype).unwrap();
        let plain = (pred.as_tensor() - &target)
            .unwrap()
            .sqr()
            .unwrap()
            .broadcast_mul(&wt)
            .unwrap()
            .mean_all()
            .unwrap();
        let (f, p) = (
            fused
                .to_dtype(DType::F64)
                .unwrap()
                .to_scalar::<f64>()
                .unwrap(),
            plain
                .to_dtype(DType::F64)
                .unwrap()
                .to_scalar::<f64>()
                .unwrap(),
        );
        assert!(
            (f - p).abs() < 1e-6 * p.abs().max(1.0),
            "{dtype:?}: {f} vs {p}"
        );
        let scaled = (fused * 3.0).unwrap(); // a non-unit upstream gradient
        let gf = scaled
            .backward()
            .unwrap()
            .get(pred.as_tensor())
            .unwrap()
            .clone();
        let gp = (plain * 3.0)
            .unwrap()
            .backward()
            .unwrap()
            .get(pred.as_tensor())
            .unwrap()
            .clone();
        let e = crate::rel_err(&gf, &gp);
        assert!(e < 1e-6, "{dtype:?}: gradient relative error {e:e}");
    }
}

#[test]
fn fused_mse_rejects_bad_shapes() {
    let z = |s: &[usize]| Tensor::zeros(s, DType::F32, &Device::Cpu).unwrap();
    assert!(matches!(
        trajectory_mse(&z(&[2, 3]), &z(&[3, 2]), None),
        Err(DmpError::Shape { what: "target", .. })
    ));
    assert!(matches!(
        trajectory_mse(&z(&[2, 3]), &z(&[2, 3]), Some(&[1.0])),
        Err(DmpError::Shape {
            what: "dof_weights",
            ..
        })
    ));
    assert!(matches!(
        trajectory_mse(&z(&[0, 3]), &z(&[0, 3]), None),
        Err(DmpError::Shape { what: "pred", .. })
    ));
}
