//! The fused residual block (with and without FiLM, on a stacked front) against the
//! composition of candle ops it replaces: values and gradients.

use crate::conv::second_half;
use crate::rel_diff;
use candle_core::{DType, Device, Tensor, Var};
use mpn_nn::SeededNormal;
use mpn_vision::conv::{conv2d_fused, ConvOptions};

#[test]
fn fused_residual_block_matches_the_composition() -> candle_core::Result<()> {
    use mpn_vision::conv::{conv2d_sum, residual_block};
    let mut normal = SeededNormal::new(27);
    let dev = Device::Cpu;
    for (b, c_in, c, h, w) in [(5, 4, 6, 9, 8), (9, 3, 16, 16, 16), (1, 2, 3, 1, 2)] {
        let x = normal.var(0f64, 1., (b, c_in, h, w), &dev)?;
        let w1 = normal.var(0f64, 0.5, (c, c_in, 3, 3), &dev)?;
        let b1 = normal.var(0f64, 0.5, c, &dev)?;
        let w2 = normal.var(0f64, 0.5, (c, c, 3, 3), &dev)?;
        let b2 = normal.var(0f64, 0.5, c, &dev)?;
        let ws = normal.var(0f64, 0.5, (c, c_in, 1, 1), &dev)?;
        let bs = normal.var(0f64, 0.5, c, &dev)?;
        let wt = block_weights([&w1, &b1, &w2, &b2, &ws, &bs].map(|v| v.as_tensor()));
        let ours = residual_block(&x, wt)?;
        // Without any gradient tracked (evaluation) `h` lives per chunk only: same values.
        let plain = [&w1, &b1, &w2, &b2, &ws, &bs].map(|v| v.detach());
        let untracked = residual_block(&x.detach(), block_weights(plain.each_ref()))?;
        assert_eq!(rel_diff(&ours, &untracked), 0.0, "untracked forward");
        // Reference: candle's own conv2d, bias, ReLU and sum.
        let hh = x
            .conv2d(&w1, 1, 2, 1, 1)?
            .broadcast_add(&b1.reshape((1, c, 1, 1))?)?
            .relu()?;
        let reference = (hh.conv2d(&w2, 1, 1, 1, 1)? + x.conv2d(&ws, 0, 2, 1, 1)?)?
            .broadcast_add(&(b2.as_tensor() + bs.as_tensor())?.reshape((1, c, 1, 1))?)?
            .relu()?;
        assert!(rel_diff(&ours, &reference) < 1e-10);
        // And the two-op composition used elsewhere.
        let h2 = conv2d_fused(
            &x,
            &w1,
            Some(&b1),
            ConvOptions {
                stride: 2,
                padding: 1,
                relu: true,
            },
        )?;
        let inputs = second_half(&h2, &w2, &x, &ws);
        let composed = conv2d_sum(&inputs, Some(&(b2.as_tensor() + bs.as_tensor())?), true)?;
        assert!(rel_diff(&ours, &composed) < 1e-10);
        let r = normal.randn(0f64, 1., ours.dims(), &dev)?;
        let ga = (&ours * &r)?.sum_all()?.backward()?;
        let gb = (&composed * &r)?.sum_all()?.backward()?;
        for (name, v) in [
            ("x", &x),
            ("w1", &w1),
            ("b1", &b1),
            ("w2", &w2),
            ("b2", &b2),
            ("ws", &ws),
            ("bs", &bs),
        ] {
            let d = rel_diff(ga.get(v).unwrap(), gb.get(v).unwrap());
            assert!(
                d < 1e-10,
                "grad of {name} differs by {d:e} ({b}, {c_in}, {c}, {h}, {w})"
            );
        }
        // A second backward pass over the same graph gives the same gradients.
        let again = (&ours * &r)?.sum_all()?.backward()?;
        assert!(rel_diff(again.get(&w1).unwrap(), ga.get(&w1).unwrap()) < 1e-12);
    }
    Ok(())
}

#[test]
fn fused_film_block_equals_candles_film_bit_for_bit() -> candle_core::Result<()> {
    use mpn_vision::conv::{residual_block, residual_block_film};
    let mut normal = SeededNormal::new(28);
    let dev = Device::Cpu;
    // The last case has enough images for several chunks per thread.
    for (b, c_in, c, h, w) in [(5, 4, 6, 9, 8), (1, 2, 3, 1, 2), (40, 4, 16, 24, 24)] {
        let x = normal.var(0f32, 1., (b, c_in, h, w), &dev)?;
        let ws = block_vars(&mut normal, c_in, c, DType::F32, &dev)?;
        let wt = block_weights(std::array::from_fn(|i| ws[i].as_tensor()));
        let film = normal.var(0f32, 0.5, (b, 2 * c), &dev)?;
        let ours = residual_block_film(&x, wt, Some(&film))?;
        // Reference: the block, then FiLM as candle's broadcast ops.
        let y = residual_block(&x, wt)?;
        let gamma = (film.narrow(1, 0, c)? + 1.0)?.reshape((b, c, 1, 1))?;
        let beta = film.narrow(1, c, c)?.reshape((b, c, 1, 1))?;
        let theirs = y.broadcast_mul(&gamma)?.broadcast_add(&beta)?;
        assert_eq!(rel_diff(&ours, &theirs), 0.0, "forward ({b}, {c_in}, {c})");
        // Without any gradient tracked (evaluation) the op takes its in-place path.
        let plain_ws: [Tensor; 6] = std::array::from_fn(|i| ws[i].detach());
        let plain = residual_block_film(
            &x.detach(),
            block_weights(plain_ws.each_ref()),
            Some(&film.detach()),
        )?;
        assert_eq!(rel_diff(&ours, &plain), 0.0, "untracked forward");
        let r = normal.randn(0f32, 1., ours.dims(), &dev)?;
        let ga = (&ours * &r)?.sum_all()?.backward()?;
        let gb = (&theirs * &r)?.sum_all()?.backward()?;
        for (name, v) in [("x", &x), ("film", &film)].into_iter().chain(
            ["w1", "b1", "w2", "b2", "ws", "bs"]
                .into_iter()
                .zip(ws.iter()),
        ) {
            let (a, t) = (ga.get(v).unwrap(), gb.get(v).unwrap());
            assert_eq!(
                rel_diff(a, t),
                0.0,
                "grad of {name} ({b}, {c_in}, {c}, {h}, {w})"
            );
        }
        // A second backward pass over the same graph gives the same gradients.
        let again = (&ours * &r)?.sum_all()?.backward()?;
        assert_eq!(
            rel_diff(again.get(&film).unwrap(), ga.get(&film).unwrap()),
            0.0
        );
        // A FiLM input of the wrong shape is an error naming it.
        let bad = Tensor::zeros((b, c), DType::F32, &dev)?;
        let e = residual_block_film(&x, wt, Some(&bad))
            .unwrap_err()
            .to_string();
        assert!(e.contains("film"), "{e}");
    }
    Ok(())
}

#[test]
fn a_block_on_a_constant_front_equals_the_block_on_the_stack() -> candle_core::Result<()> {
    use mpn_vision::conv::{cat_channels, residual_block_film, residual_block_film_stacked};
    let mut normal = SeededNormal::new(29);
    let dev = Device::Cpu;
    // The last case has enough images for several chunks per thread.
    for (b, c_f, c_x, c, h, w) in [
        (3, 3, 1, 5, 9, 8),
        (2, 1, 2, 3, 7, 6),
        (1, 2, 1, 3, 1, 2),
        (33, 3, 1, 8, 12, 12),
    ] {
        let c_in = c_f + c_x;
        let front = normal.randn(0f64, 1., (b, c_f, h, w), &dev)?;
        let x = normal.var(0f64, 1., (b, c_x, h, w), &dev)?;
        let ws = block_vars(&mut normal, c_in, c, DType::F64, &dev)?;
        let wt = block_weights(std::array::from_fn(|i| ws[i].as_tensor()));
        let film = normal.var(0f64, 0.5, (b, 2 * c), &dev)?;
        let whole = residual_block_film(&cat_channels(&front, &x)?, wt, Some(&film))?;
        let part = residual_block_film_stacked(&front, &x, wt, Some(&film))?;
        let case = format!("({b}, {c_f} + {c_x}, {c}, {h}, {w})");
        assert_eq!(rel_diff(&whole, &part), 0.0, "forward {case}");
        // Without any gradient tracked (evaluation) too.
        let plain_ws: [Tensor; 6] = std::array::from_fn(|i| ws[i].detach());
        let plain = residual_block_film_stacked(
            &front,
            &x.detach(),
            block_weights(plain_ws.each_ref()),
            Some(&film.detach()),
        )?;
        assert_eq!(rel_diff(&whole, &plain), 0.0, "untracked forward {case}");
        let r = normal.randn(0f64, 1., whole.dims(), &dev)?;
        let ga = (&whole * &r)?.sum_all()?.backward()?;
        let gb = (&part * &r)?.sum_all()?.backward()?;
        for (name, v) in [("film", &film)].into_iter().chain(
            ["w1", "b1", "w2", "b2", "ws", "bs"]
                .into_iter()
                .zip(ws.iter()),
        ) {
            let (a, t) = (ga.get(v).unwrap(), gb.get(v).unwrap());
            assert_eq!(rel_diff(a, t), 0.0, "grad of {name} {case}");
        }
        let (dx_whole, dx_part) = (ga.get(&x).unwrap(), gb.get(&x).unwrap());
        assert_eq!(dx_part.dims(), x.dims());
        let d = rel_diff(dx_whole, dx_part);
        assert!(d < 1e-12, "grad of x differs by {d:e} {case}");
        // Without FiLM (the op's two-input form) too.
        let whole_plain = residual_block_film(&cat_channels(&front, &x)?, wt, None)?;
        let part_plain = residual_block_film_stacked(&front, &x, wt, None)?;
        let case_plain = format!("without FiLM {case}");
        assert_eq!(
            rel_diff(&whole_plain, &part_plain),
            0.0,
            "forward {case_plain}"
        );
        let ga = (&whole_plain * &r)?.sum_all()?.backward()?;
        let gb = (&part_plain * &r)?.sum_all()?.backward()?;
        for v in [&x].into_iter().chain(ws.iter()) {
            let d = rel_diff(ga.get(v).unwrap(), gb.get(v).unwrap());
            assert!(d < 1e-12, "a gradient differs by {d:e} {case_plain}");
        }
        // A front that tracks a gradient takes the stacked path and gets its gradient.
        let fv = Var::from_tensor(&front)?;
        let tracked = residual_block_film_stacked(&fv, &x, wt, Some(&film))?;
        assert_eq!(rel_diff(&whole, &tracked), 0.0, "tracked front {case}");
        let g = (&tracked * &r)?.sum_all()?.backward()?;
        assert!(
            g.get(&fv).is_some(),
            "no gradient for a tracked front {case}"
        );
    }
    // A front of another batch or size is an error naming it.
    let x = Tensor::zeros((2, 1, 4, 4), DType::F32, &dev)?;
    let front = Tensor::zeros((2, 3, 4, 5), DType::F32, &dev)?;
    let ws: [Tensor; 6] = [
        Tensor::zeros((3, 4, 3, 3), DType::F32, &dev)?,
        Tensor::zeros(3, DType::F32, &dev)?,
        Tensor::zeros((3, 3, 3, 3), DType::F32, &dev)?,
        Tensor::zeros(3, DType::F32, &dev)?,
        Tensor::zeros((3, 4, 1, 1), DType::F32, &dev)?,
        Tensor::zeros(3, DType::F32, &dev)?,
    ];
    let e = residual_block_film_stacked(&front, &x, block_weights(ws.each_ref()), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("front"), "{e}");
    Ok(())
}

/// Random weights of a `c_in → c` residual block as variables, in [`block_weights`]' order.
pub(crate) fn block_vars(
    normal: &mut SeededNormal,
    c_in: usize,
    c: usize,
    dtype: DType,
    dev: &Device,
) -> candle_core::Result<Vec<Var>> {
    [
        vec![c, c_in, 3, 3],
        vec![c],
        vec![c, c, 3, 3],
        vec![c],
        vec![c, c_in, 1, 1],
        vec![c],
    ]
    .into_iter()
    .map(|s| Var::from_tensor(&normal.randn(0f32, 0.5, s, dev)?.to_dtype(dtype)?))
    .collect()
}

/// A block's six weights in the order w1, b1, w2, b2, ws, bs.
pub(crate) fn block_weights(t: [&Tensor; 6]) -> mpn_vision::conv::BlockWeights<'_> {
    let [w1, b1, w2, b2, ws, bs] = t;
    mpn_vision::conv::BlockWeights {
        w1,
        b1,
        w2,
        b2,
        ws,
        bs,
    }
}
