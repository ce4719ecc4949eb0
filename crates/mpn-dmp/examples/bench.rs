//! Times the operator rollout at 256 × 7 × 25 × 400 (forward; forward + trajectory-MSE loss +
//! backward to y0, g and w, both unfused (`rollout` + `trajectory_mse`) and fused
//! (`Dmp::rollout_mse`)) and the step-wise integrator; prints medians over repeated runs
//! after warm-up.
//!
//! `cargo run --release -p mpn-dmp --example bench -- --json`

use std::time::Instant;

use anyhow::Result;
use candle_core::{DType, Device, Tensor, Var};
use clap::Parser;
use mpn_dmp::{trajectory_mse, Dmp, DmpConfig, DmpParams};

#[derive(Parser)]
#[command(about = "Benchmark mpn-dmp rollouts (median of repeated runs)")]
struct Args {
    /// Print one JSON line instead of a table.
    #[arg(long)]
    json: bool,
    /// Batch size.
    #[arg(long, default_value_t = 256)]
    batch: usize,
    /// Degrees of freedom.
    #[arg(long, default_value_t = 7)]
    dofs: usize,
    /// Basis functions per DOF.
    #[arg(long, default_value_t = 25)]
    basis: usize,
    /// Time steps.
    #[arg(long, default_value_t = 400)]
    steps: usize,
    /// Timed runs per measurement (after 5 warm-up runs).
    #[arg(long, default_value_t = 50)]
    runs: usize,
}

/// Tensor buffers are allocated and freed every step; mimalloc keeps the pages mapped.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn median_ms(runs: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    for _ in 0..5 {
        f()?;
    }
    let mut t = Vec::with_capacity(runs);
    for _ in 0..runs {
        let start = Instant::now();
        f()?;
        t.push(start.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(f64::total_cmp);
    Ok(t[t.len() / 2])
}

fn main() -> Result<()> {
    let a = Args::parse();
    let dev = Device::Cpu;
    let cfg = DmpConfig::new(a.dofs, a.basis, a.steps, 1.0 / a.steps as f64);
    let mut dmp = Dmp::new(cfg, &dev, DType::F32)?;
    // Inputs in a training loop are network outputs; skip the host-side finiteness check.
    dmp.set_check_finite(false);
    let (b, d, k) = (a.batch, a.dofs, a.basis);
    let ramp = |n: usize, s: f32| {
        (0..n)
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 * s - s / 2.0)
            .collect::<Vec<_>>()
    };
    let y0 = Var::from_vec(ramp(b * d, 2.0), (b, d), &dev)?;
    let g = Var::from_vec(ramp(b * d, 3.0), (b, d), &dev)?;
    let w = Var::from_vec(ramp(b * d * k, 200.0), (b, d, k), &dev)?;
    let p = DmpParams::new(
        y0.as_tensor().clone(),
        g.as_tensor().clone(),
        w.as_tensor().clone(),
    );
    let target = Tensor::zeros((b, a.steps, d), DType::F32, &dev)?;
    let forward = median_ms(a.runs, || {
        dmp.rollout(&p)?;
        Ok(())
    })?;
    let forward_backward = median_ms(a.runs, || {
        let y = dmp.rollout(&p)?;
        let loss = trajectory_mse(&y, &target, None)?;
        let grads = loss.backward()?;
        anyhow::ensure!(
            grads.get(w.as_tensor()).is_some(),
            "no gradient for the weights"
        );
        Ok(())
    })?;
    let fused_forward = median_ms(a.runs, || {
        dmp.rollout_mse(&p, &target, None)?;
        Ok(())
    })?;
    let fused_forward_backward = median_ms(a.runs, || {
        let grads = dmp.rollout_mse(&p, &target, None)?.backward()?;
        for v in [&y0, &g, &w] {
            anyhow::ensure!(grads.get(v.as_tensor()).is_some(), "missing a gradient");
        }
        Ok(())
    })?;
    let stepwise = median_ms(a.runs.min(20), || {
        dmp.rollout_stepwise(&p)?;
        Ok(())
    })?;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "batch": b, "dofs": d, "basis": k, "steps": a.steps,
                "forward_ms": forward, "forward_backward_ms": forward_backward,
                "fused_forward_ms": fused_forward,
                "fused_forward_backward_ms": fused_forward_backward,
                "stepwise_forward_ms": stepwise,
            })
        );
    } else {
        println!("{b} × {d} × {k} × {} (median of {} runs)", a.steps, a.runs);
        println!("  operator forward           {forward:8.3} ms");
        println!("  operator forward+backward  {forward_backward:8.3} ms");
        println!("  fused rollout_mse forward  {fused_forward:8.3} ms");
        println!("  fused rollout_mse fwd+bwd  {fused_forward_backward:8.3} ms");
        println!("  step-wise forward          {stepwise:8.3} ms");
    }
    Ok(())
}
