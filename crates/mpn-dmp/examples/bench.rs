//! Times the operator rollout at 256 × 7 × 25 × 400 (forward; forward + trajectory-MSE loss +
//! backward to y0, g and w, both unfused (`rollout` + `trajectory_mse`) and fused
//! (`Dmp::rollout_mse`)), the fused op's two matrix products alone (its GEMM limit,
//! `Dmp::rollout_mse_gemms`, per block as the op calls them and as two whole-batch calls)
//! and the step-wise integrator; prints medians over repeated runs after warm-up. The
//! measurements other than the step-wise one are interleaved run by run, so a change in
//! machine load shifts them together and their ratios stay comparable.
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

/// Tensor buffers are allocated and freed every step; mimalloc reuses them instead of
/// glibc's returning large blocks to the OS at once.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Medians (ms) of each of `fs`, run round-robin: 5 warm-up rounds, then `runs` timed ones.
fn interleaved_medians(runs: usize, fs: &mut [&mut dyn FnMut() -> Result<()>]) -> Result<Vec<f64>> {
    let mut t = vec![Vec::with_capacity(runs); fs.len()];
    for round in 0..runs + 5 {
        for (f, t) in fs.iter_mut().zip(&mut t) {
            let start = Instant::now();
            f()?;
            if round >= 5 {
                t.push(start.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    Ok(t.into_iter()
        .map(|mut t| {
            t.sort_by(f64::total_cmp);
            t[t.len() / 2]
        })
        .collect())
}

fn main() -> Result<()> {
    let a = Args::parse();
    // As `xtask` does: candle 0.11 re-reads /proc/cpuinfo on every CPU matmul unless
    // RAYON_NUM_THREADS is set. Set before any tensor work, while this is the only thread.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        std::env::set_var("RAYON_NUM_THREADS", n.to_string());
    }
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
    let mut forward = || -> Result<()> {
        dmp.rollout(&p)?;
        Ok(())
    };
    let mut forward_backward = || -> Result<()> {
        let y = dmp.rollout(&p)?;
        let loss = trajectory_mse(&y, &target, None)?;
        let grads = loss.backward()?;
        anyhow::ensure!(
            grads.get(w.as_tensor()).is_some(),
            "no gradient for the weights"
        );
        Ok(())
    };
    let mut fused_forward = || -> Result<()> {
        dmp.rollout_mse(&p, &target, None)?;
        Ok(())
    };
    let mut fused_forward_backward = || -> Result<()> {
        let grads = dmp.rollout_mse(&p, &target, None)?.backward()?;
        for v in [&y0, &g, &w] {
            anyhow::ensure!(grads.get(v.as_tensor()).is_some(), "missing a gradient");
        }
        Ok(())
    };
    let mut gemm = || Ok(dmp.rollout_mse_gemms(b, false)?);
    let mut gemm_whole = || Ok(dmp.rollout_mse_gemms(b, true)?);
    let m = interleaved_medians(
        a.runs,
        &mut [
            &mut forward,
            &mut forward_backward,
            &mut fused_forward,
            &mut fused_forward_backward,
            &mut gemm,
            &mut gemm_whole,
        ],
    )?;
    let [forward, forward_backward, fused_forward, fused_forward_backward, gemm, gemm_whole] =
        m[..]
    else {
        unreachable!("one median per measurement")
    };
    let limit_ratio = fused_forward_backward / gemm;
    let stepwise = interleaved_medians(
        a.runs.min(20),
        &mut [&mut || -> Result<()> {
            dmp.rollout_stepwise(&p)?;
            Ok(())
        }],
    )?[0];
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "batch": b, "dofs": d, "basis": k, "steps": a.steps,
                "forward_ms": forward, "forward_backward_ms": forward_backward,
                "fused_forward_ms": fused_forward,
                "fused_forward_backward_ms": fused_forward_backward,
                "gemm_ms": gemm, "gemm_whole_ms": gemm_whole, "limit_ratio": limit_ratio,
                "stepwise_forward_ms": stepwise, "threads": candle_core::utils::get_num_threads(),
            })
        );
    } else {
        println!("{b} × {d} × {k} × {} (median of {} runs)", a.steps, a.runs);
        println!("  operator forward           {forward:8.3} ms");
        println!("  operator forward+backward  {forward_backward:8.3} ms");
        println!("  fused rollout_mse forward  {fused_forward:8.3} ms");
        println!("  fused rollout_mse fwd+bwd  {fused_forward_backward:8.3} ms");
        println!("  its GEMMs alone (blocked)  {gemm:8.3} ms   limit ratio {limit_ratio:.2}");
        println!("  its GEMMs alone (whole)    {gemm_whole:8.3} ms");
        println!("  step-wise forward          {stepwise:8.3} ms");
    }
    Ok(())
}
