//! `residual_trunk` against the chain of separate block ops it replaces.

use candle_core::{DType, Device, Tensor};
use mpn_nn::SeededNormal;
use mpn_vision::conv::{
    residual_block_film, residual_block_film_stacked, residual_trunk, TrunkBlock,
};

use super::block::{block_vars, block_weights};
use super::rel_diff;

/// The blocks as separate ops (the reference).
fn chained(front: &Tensor, x: &Tensor, blocks: &[TrunkBlock<'_>]) -> candle_core::Result<Tensor> {
    let mut y = residual_block_film_stacked(front, x, blocks[0].weights, blocks[0].film)?;
    for b in &blocks[1..] {
        y = residual_block_film(&y, b.weights, b.film)?;
    }
    Ok(y)
}

#[test]
fn a_trunk_equals_its_blocks_chained() -> candle_core::Result<()> {
    let mut normal = SeededNormal::new(21);
    let dev = Device::Cpu;
    // The last case has enough images for several chunks per thread in every block.
    for (b, c_f, c_x, widths, h, w) in [
        (3usize, 3usize, 1usize, vec![5usize, 6, 7], 17usize, 16usize),
        (2, 2, 2, vec![3], 5, 6),
        (1, 1, 1, vec![2, 3], 1, 2),
        (40, 3, 1, vec![8, 16, 32], 24, 24),
    ] {
        let case = format!("({b}, {c_f} + {c_x}, {widths:?}, {h}, {w})");
        let front = normal.randn(0f32, 1., (b, c_f, h, w), &dev)?;
        let x = normal.var(0f32, 1., (b, c_x, h, w), &dev)?;
        let mut c_in = c_f + c_x;
        let (mut vars, mut films) = (Vec::new(), Vec::new());
        for &c in &widths {
            vars.push(block_vars(&mut normal, c_in, c, DType::F32, &dev)?);
            films.push(normal.var(0f32, 0.5, (b, 2 * c), &dev)?);
            c_in = c;
        }
        for filmed in [true, false] {
            let blocks: Vec<TrunkBlock<'_>> = (vars.iter().zip(&films))
                .map(|(v, f)| TrunkBlock {
                    weights: block_weights(std::array::from_fn(|i| v[i].as_tensor())),
                    film: filmed.then(|| f.as_tensor()),
                })
                .collect();
            let ours = residual_trunk(Some(&front), &x, &blocks)?;
            let theirs = chained(&front, &x, &blocks)?;
            assert_eq!(
                rel_diff(&ours, &theirs),
                0.0,
                "forward {case}, FiLM {filmed}"
            );
            // Without any gradient tracked (evaluation) too.
            let plain_vars: Vec<[Tensor; 6]> = (vars.iter())
                .map(|v| std::array::from_fn(|i| v[i].detach()))
                .collect();
            let plain_films: Vec<Tensor> = films.iter().map(|f| f.detach()).collect();
            let plain: Vec<TrunkBlock<'_>> = (plain_vars.iter().zip(&plain_films))
                .map(|(v, f)| TrunkBlock {
                    weights: block_weights(v.each_ref()),
                    film: filmed.then_some(f),
                })
                .collect();
            let untracked = residual_trunk(Some(&front), &x.detach(), &plain)?;
            assert_eq!(
                rel_diff(&untracked, &theirs),
                0.0,
                "untracked {case}, FiLM {filmed}"
            );
            let r = normal.randn(0f32, 1., ours.dims(), &dev)?;
            let ga = (&ours * &r)?.sum_all()?.backward()?;
            let gb = (&theirs * &r)?.sum_all()?.backward()?;
            let mut checked = 0;
            for v in [&x]
                .into_iter()
                .chain(vars.iter().flatten())
                .chain(films.iter().filter(|_| filmed))
            {
                let (a, t) = (ga.get(v).expect("ours"), gb.get(v).expect("chained"));
                assert_eq!(
                    rel_diff(a, t),
                    0.0,
                    "gradient {checked} {case}, FiLM {filmed}"
                );
                checked += 1;
            }
            assert_eq!(
                checked,
                1 + 6 * widths.len() + usize::from(filmed) * widths.len()
            );
            // A second backward pass over the same graph gives the same gradients.
            let again = (&ours * &r)?.sum_all()?.backward()?;
            assert_eq!(rel_diff(again.get(&x).unwrap(), ga.get(&x).unwrap()), 0.0);
        }
        // FiLM on some blocks only takes the chain of blocks.
        if widths.len() > 1 {
            let blocks: Vec<TrunkBlock<'_>> = (vars.iter().zip(&films).enumerate())
                .map(|(i, (v, f))| TrunkBlock {
                    weights: block_weights(std::array::from_fn(|i| v[i].as_tensor())),
                    film: (i == 0).then(|| f.as_tensor()),
                })
                .collect();
            let ours = residual_trunk(Some(&front), &x, &blocks)?;
            assert_eq!(
                rel_diff(&ours, &chained(&front, &x, &blocks)?),
                0.0,
                "mixed {case}"
            );
        }
    }
    Ok(())
}

#[test]
fn a_trunk_names_the_block_input_that_does_not_fit() -> candle_core::Result<()> {
    let dev = Device::Cpu;
    let mut normal = SeededNormal::new(2);
    let x = Tensor::zeros((2, 4, 8, 8), DType::F32, &dev)?;
    let first = block_vars(&mut normal, 4, 3, DType::F32, &dev)?;
    // The second block expects 5 input channels, the first gives 3.
    let second = block_vars(&mut normal, 5, 6, DType::F32, &dev)?;
    let blocks: Vec<TrunkBlock<'_>> = [&first, &second]
        .iter()
        .map(|v| TrunkBlock {
            weights: block_weights(std::array::from_fn(|i| v[i].as_tensor())),
            film: None,
        })
        .collect();
    let e = residual_trunk(None, &x, &blocks).unwrap_err().to_string();
    assert!(e.contains("w1") && e.contains("expected"), "{e}");
    let front = Tensor::zeros((2, 3, 8, 9), DType::F32, &dev)?;
    let e = residual_trunk(Some(&front), &x, &blocks[..1])
        .unwrap_err()
        .to_string();
    assert!(e.contains("front"), "{e}");
    Ok(())
}
