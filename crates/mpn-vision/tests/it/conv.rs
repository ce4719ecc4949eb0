//! The fast convolution against candle's `conv2d`: values and gradients.

use crate::rel_diff;
use candle_core::{DType, Device, Tensor, Var};
use mpn_nn::SeededNormal;
use mpn_vision::conv::{conv2d, conv2d_fused, conv2d_sum, ConvInput, ConvOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Debug, Clone, Copy)]
struct Case {
    b: usize,
    c_in: usize,
    c_out: usize,
    h: usize,
    w: usize,
    kh: usize,
    kw: usize,
    stride: usize,
    padding: usize,
    relu: bool,
    bias: bool,
}

fn random_case(rng: &mut ChaCha8Rng) -> Case {
    loop {
        let c = Case {
            b: rng.random_range(1..=7),
            c_in: rng.random_range(1..=5),
            c_out: rng.random_range(1..=6),
            h: rng.random_range(1..=11),
            w: rng.random_range(1..=11),
            kh: rng.random_range(1..=3),
            kw: rng.random_range(1..=3),
            stride: rng.random_range(1..=3),
            padding: rng.random_range(0..=2),
            relu: rng.random_bool(0.5),
            bias: rng.random_bool(0.7),
        };
        if c.h + 2 * c.padding >= c.kh && c.w + 2 * c.padding >= c.kw {
            return c;
        }
    }
}

/// Reference: candle's conv2d (+ bias, + relu).
fn reference(x: &Tensor, w: &Tensor, b: Option<&Tensor>, c: &Case) -> candle_core::Result<Tensor> {
    let mut y = x.conv2d(w, c.padding, c.stride, 1, 1)?;
    if let Some(b) = b {
        y = y.broadcast_add(&b.reshape((1, c.c_out, 1, 1))?)?;
    }
    if c.relu {
        y = y.relu()?;
    }
    Ok(y)
}

/// Independent reference built from differentiable candle ops only (pad, index_select,
/// matmul): `y = Σ_{i,j} x_pad[:, :, i + s·oh, j + s·ow] · w[:, :, i, j]`.
fn naive(x: &Tensor, w: &Tensor, b: Option<&Tensor>, c: &Case) -> candle_core::Result<Tensor> {
    let dev = x.device();
    let xp = x
        .pad_with_zeros(2, c.padding, c.padding)?
        .pad_with_zeros(3, c.padding, c.padding)?;
    let oh = (c.h + 2 * c.padding - c.kh) / c.stride + 1;
    let ow = (c.w + 2 * c.padding - c.kw) / c.stride + 1;
    let mut y: Option<Tensor> = None;
    for i in 0..c.kh {
        for j in 0..c.kw {
            let rows: Vec<u32> = (0..oh).map(|o| (i + c.stride * o) as u32).collect();
            let cols: Vec<u32> = (0..ow).map(|o| (j + c.stride * o) as u32).collect();
            let patch = xp
                .index_select(&Tensor::new(rows.as_slice(), dev)?, 2)?
                .index_select(&Tensor::new(cols.as_slice(), dev)?, 3)?; // (B, C_in, oh, ow)
            let p2 = patch
                .permute((0, 2, 3, 1))?
                .reshape((c.b * oh * ow, c.c_in))?;
            let wij = w
                .narrow(2, i, 1)?
                .narrow(3, j, 1)?
                .reshape((c.c_out, c.c_in))?;
            let t = p2.matmul(&wij.t()?)?; // (B·oh·ow, C_out)
            y = Some(match y {
                None => t,
                Some(acc) => (acc + t)?,
            });
        }
    }
    let mut y = y
        .expect("kernel has at least one tap")
        .reshape((c.b, oh, ow, c.c_out))?
        .permute((0, 3, 1, 2))?;
    if let Some(b) = b {
        y = y.broadcast_add(&b.reshape((1, c.c_out, 1, 1))?)?;
    }
    if c.relu {
        y = y.relu()?;
    }
    Ok(y)
}

/// candle 0.11's conv2d backward derives the `conv_transpose2d` output padding from the height
/// alone (and underflows for large padding), so it is wrong or panics when the two axes have
/// different remainders `(n + 2p − k) mod s`. Such cases are checked against [`naive`] only.
fn candle_backward_is_valid(c: &Case) -> bool {
    let oh = (c.h + 2 * c.padding - c.kh) / c.stride + 1;
    let ow = (c.w + 2 * c.padding - c.kw) / c.stride + 1;
    (c.h + 2 * c.padding - c.kh) % c.stride == (c.w + 2 * c.padding - c.kw) % c.stride
        && (oh - 1) * c.stride + c.kh >= 2 * c.padding
        && (ow - 1) * c.stride + c.kw >= 2 * c.padding
}

/// Compares values and the gradients of x, w (and bias) for `loss = Σ y ⊙ R` with the naive
/// reference and with candle's `conv2d` (where its backward pass is valid, see
/// [`candle_backward_is_valid`]). Returns whether candle's backward ran.
fn check(c: &Case, dtype: DType, tol: f64, seed: u64) -> candle_core::Result<bool> {
    let dev = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut rnd = |shape: &[usize]| -> candle_core::Result<Tensor> {
        let n: usize = shape.iter().product();
        let v: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        Tensor::from_vec(v, shape, &dev)?.to_dtype(dtype)
    };
    let x = Var::from_tensor(&rnd(&[c.b, c.c_in, c.h, c.w])?)?;
    let w = Var::from_tensor(&rnd(&[c.c_out, c.c_in, c.kh, c.kw])?)?;
    let bias = Var::from_tensor(&rnd(&[c.c_out])?)?;
    let b = c.bias.then(|| bias.as_tensor());
    let opt = ConvOptions {
        stride: c.stride,
        padding: c.padding,
        relu: c.relu,
    };
    let ours = conv2d_fused(&x, &w, b, opt)?;
    let theirs = reference(&x, &w, b, c)?;
    assert_eq!(ours.dims(), theirs.dims(), "{c:?}");
    let d = rel_diff(&ours, &theirs);
    assert!(d < tol, "values differ by {d:e} for {c:?}");

    let slow = naive(&x, &w, b, c)?;
    let d = rel_diff(&slow, &theirs);
    assert!(
        d < tol,
        "the naive reference differs from candle by {d:e} for {c:?}"
    );

    let r = rnd(ours.dims())?;
    let g_ours = (&ours * &r)?.sum_all()?.backward()?;
    let g_slow = (&slow * &r)?.sum_all()?.backward()?;
    let g_candle = if candle_backward_is_valid(c) {
        Some((&theirs * &r)?.sum_all()?.backward()?)
    } else {
        None
    };
    let mut vars = vec![("x", &x), ("w", &w)];
    if c.bias {
        vars.push(("bias", &bias));
    }
    for (name, v) in vars {
        let a = g_ours
            .get(v)
            .unwrap_or_else(|| panic!("no grad for {name}, {c:?}"));
        let e = g_slow
            .get(v)
            .unwrap_or_else(|| panic!("no reference grad for {name}"));
        let d = rel_diff(a, e);
        assert!(
            d < tol,
            "grad of {name} differs from naive by {d:e} for {c:?}"
        );
        if let Some(gc) = &g_candle {
            let e = gc
                .get(v)
                .unwrap_or_else(|| panic!("no candle grad for {name}"));
            let d = rel_diff(a, e);
            assert!(
                d < tol,
                "grad of {name} differs from candle by {d:e} for {c:?}"
            );
        }
    }
    Ok(g_candle.is_some())
}

#[test]
fn random_shapes_match_candle_f64() -> candle_core::Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut with_candle = 0;
    for i in 0..60 {
        let c = random_case(&mut rng);
        with_candle += usize::from(check(&c, DType::F64, 1e-10, 1000 + i)?);
    }
    // Most cases must also have been checked against candle's own gradients.
    assert!(
        with_candle >= 30,
        "candle's backward ran on {with_candle}/60 cases"
    );
    Ok(())
}

#[test]
fn random_shapes_match_candle_f32() -> candle_core::Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    for i in 0..40 {
        let c = random_case(&mut rng);
        check(&c, DType::F32, 1e-5, 2000 + i)?;
    }
    Ok(())
}

#[test]
fn encoder_shapes_match_candle() -> candle_core::Result<()> {
    // The layer shapes of the encoder (batch reduced), incl. stride 2 and the 1×1 shortcut,
    // with a batch that splits into several ragged chunks.
    let shapes = [
        (4, 16, 32, 3, 2, 1),
        (16, 16, 16, 3, 1, 1),
        (4, 16, 32, 1, 2, 0),
        (16, 32, 16, 3, 2, 1),
        (32, 32, 8, 3, 1, 1),
    ];
    for (i, &(c_in, c_out, hw, k, stride, padding)) in shapes.iter().enumerate() {
        for relu in [false, true] {
            let c = Case {
                b: 9,
                c_in,
                c_out,
                h: hw,
                w: hw,
                kh: k,
                kw: k,
                stride,
                padding,
                relu,
                bias: true,
            };
            assert!(check(&c, DType::F32, 2e-5, 3000 + i as u64)?, "{c:?}");
        }
    }
    Ok(())
}

#[test]
fn a_wrong_result_is_detected() -> candle_core::Result<()> {
    let mut normal = SeededNormal::new(23);
    // Guard against a vacuous comparison: a perturbed kernel must fail the tolerance.
    let dev = Device::Cpu;
    let x = normal.randn(0f32, 1., (2, 3, 6, 6), &dev)?;
    let w = normal.randn(0f32, 1., (4, 3, 3, 3), &dev)?;
    let w2 = (w.clone() + 1e-3)?;
    let d = rel_diff(&conv2d(&x, &w2, 1, 1)?, &x.conv2d(&w, 1, 1, 1, 1)?);
    assert!(d > 1e-5, "{d}");
    Ok(())
}

#[test]
fn gradient_only_where_needed() -> candle_core::Result<()> {
    let mut normal = SeededNormal::new(24);
    // A constant input gets no gradient, the weight still does.
    let dev = Device::Cpu;
    let x = normal.randn(0f32, 1., (2, 3, 5, 5), &dev)?;
    let w = normal.var(0f32, 1., (4, 3, 3, 3), &dev)?;
    let g = conv2d(&x, &w, 2, 1)?.sum_all()?.backward()?;
    assert!(g.get(&x).is_none());
    let reference = x.conv2d(&w, 1, 2, 1, 1)?.sum_all()?.backward()?;
    assert!(rel_diff(g.get(&w).unwrap(), reference.get(&w).unwrap()) < 1e-5);
    Ok(())
}

#[test]
fn bad_arguments_are_errors() {
    let dev = Device::Cpu;
    let x = Tensor::zeros((1, 3, 4, 4), DType::F32, &dev).unwrap();
    let w = Tensor::zeros((2, 2, 3, 3), DType::F32, &dev).unwrap();
    assert!(conv2d(&x, &w, 1, 1).is_err(), "channel mismatch");
    let w = Tensor::zeros((2, 3, 7, 7), DType::F32, &dev).unwrap();
    assert!(conv2d(&x, &w, 1, 1).is_err(), "kernel larger than input");
    let w = Tensor::zeros((2, 3, 3, 3), DType::F32, &dev).unwrap();
    assert!(conv2d(&x, &w, 0, 1).is_err(), "stride 0");
    let b = Tensor::zeros(3, DType::F32, &dev).unwrap();
    let opt = ConvOptions::default();
    assert!(conv2d_fused(&x, &w, Some(&b), opt).is_err(), "bias size");
}

#[test]
fn two_input_sum_matches_separate_convolutions() -> candle_core::Result<()> {
    let mut normal = SeededNormal::new(25);
    // relu(conv3×3,s1,p1(h) + conv1×1,s2(x) + b): the residual block's second half.
    let dev = Device::Cpu;
    for (b, c_in, c, hw, relu) in [
        (5, 3, 4, 9, true),
        (9, 4, 16, 16, false),
        (1, 2, 3, 2, true),
    ] {
        let oh = (hw - 1) / 2 + 1;
        let x = normal.var(0f64, 1., (b, c_in, hw, hw), &dev)?;
        let h = normal.var(0f64, 1., (b, c, oh, oh), &dev)?;
        let w2 = normal.var(0f64, 1., (c, c, 3, 3), &dev)?;
        let ws = normal.var(0f64, 1., (c, c_in, 1, 1), &dev)?;
        let bias = normal.var(0f64, 1., c, &dev)?;
        let inputs = second_half(&h, &w2, &x, &ws);
        let ours = conv2d_sum(&inputs, Some(&bias), relu)?;
        let mut reference = (h.conv2d(&w2, 1, 1, 1, 1)? + x.conv2d(&ws, 0, 2, 1, 1)?)?
            .broadcast_add(&bias.reshape((1, c, 1, 1))?)?;
        if relu {
            reference = reference.relu()?;
        }
        assert!(rel_diff(&ours, &reference) < 1e-10);
        let r = normal.randn(0f64, 1., ours.dims(), &dev)?;
        let ga = (&ours * &r)?.sum_all()?.backward()?;
        let gb = (&reference * &r)?.sum_all()?.backward()?;
        for (name, v) in [
            ("x", &x),
            ("h", &h),
            ("w2", &w2),
            ("ws", &ws),
            ("bias", &bias),
        ] {
            let d = rel_diff(ga.get(v).unwrap(), gb.get(v).unwrap());
            assert!(d < 1e-10, "grad of {name} differs by {d:e}");
        }
    }
    // Mismatched output grids are an error.
    let x = Tensor::zeros((1, 2, 8, 8), DType::F32, &dev)?;
    let w = Tensor::zeros((3, 2, 3, 3), DType::F32, &dev)?;
    let bad = [
        ConvInput {
            x: &x,
            w: &w,
            stride: 1,
            padding: 1,
        },
        ConvInput {
            x: &x,
            w: &w,
            stride: 2,
            padding: 1,
        },
    ];
    assert!(conv2d_sum(&bad, None, false).is_err());
    assert!(conv2d_sum(&[], None, false).is_err());
    Ok(())
}

#[test]
fn cat_channels_matches_candle_cat() -> candle_core::Result<()> {
    use mpn_vision::conv::cat_channels;
    let mut normal = SeededNormal::new(26);
    let dev = Device::Cpu;
    let img = normal.randn(0f32, 1., (3, 2, 4, 5), &dev)?;
    let map = normal.var(0f32, 1., (3, 1, 4, 5), &dev)?;
    let ours = cat_channels(&img, &map)?;
    let theirs = Tensor::cat(&[&img, map.as_tensor()], 1)?;
    assert_eq!(rel_diff(&ours, &theirs), 0.0);
    let r = normal.randn(0f32, 1., ours.dims(), &dev)?;
    let ga = (&ours * &r)?.sum_all()?.backward()?;
    let gb = (&theirs * &r)?.sum_all()?.backward()?;
    assert_eq!(rel_diff(ga.get(&map).unwrap(), gb.get(&map).unwrap()), 0.0);
    assert!(ga.get(&img).is_none(), "no gradient for the constant image");
    Ok(())
}

/// The inputs of the residual block's second half: a 3 × 3 stride-1 convolution of `h` and
/// the 1 × 1 stride-2 shortcut of `x`.
pub(crate) fn second_half<'a>(
    h: &'a Tensor,
    w2: &'a Tensor,
    x: &'a Tensor,
    ws: &'a Tensor,
) -> [ConvInput<'a>; 2] {
    [
        ConvInput {
            x: h,
            w: w2,
            stride: 1,
            padding: 1,
        },
        ConvInput {
            x,
            w: ws,
            stride: 2,
            padding: 0,
        },
    ]
}
