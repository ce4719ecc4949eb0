//! `cargo xtask bench`: every stage of the pipeline at fixed sizes, as one JSON object.
//!
//! Sizes: DMP 256 × 7 × 25 × 400; data generation and rendering on the paper preset's
//! settings; a training step (loss, backward, gradient clip, AdamW) of the paper preset's
//! model at its batch size on synthetic data; 1024² f32 matmul as the machine's reference;
//! evaluation episodes (render, policy with MC passes, physics) with an untrained
//! paper-preset MPN; and the full default evaluation of the shipped checkpoint
//! (`eval_wall_s`).
//!
//! Ratios that compare with a limit are taken in the same run: `dmp_limit_ratio` (the fused
//! DMP loss against its two matrix products alone, interleaved) and `train_vs_matmul`
//! (`train_step_gflops / matmul_gflops`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use mpn_data::{generate_episode, DataPreset, NoProgress};
use mpn_dmp::{Dmp, DmpConfig, DmpParams};
use mpn_eval::{evaluate, EvalCondition, EvalOptions};
use mpn_nn::SeededNormal;
use mpn_train::batch::Batch;
use mpn_train::model::{Mpn, MpnInput, DOFS};
use mpn_train::optim::AdamW;
use mpn_train::run::{named_vars, save_weights};
use mpn_train::vocab::Language;
use mpn_train::RunConfig;
use rayon::prelude::*;

use crate::device::DeviceArg;
use crate::util::{create_parent, print_line, workspace_root};

/// Arguments of `bench`.
#[derive(clap::Args)]
pub struct Args {
    /// The figures are printed as one JSON line on stdout in any case; with FILE, also
    /// written there (`--json` alone, as in `cargo xtask bench --json`, only prints).
    #[arg(long, value_name = "FILE", num_args = 0..=1)]
    json: Option<Option<PathBuf>>,
    /// Timed repetitions per micro-benchmark, at least: each goes on until its timed runs
    /// span half a second, after a warm-up (medians are reported).
    #[arg(long, default_value_t = 20)]
    runs: usize,
    /// Tensor device of the DMP, matmul, training-step and evaluation benchmarks (data
    /// generation and rendering are CPU-only). Timings on CUDA synchronize the device.
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
    /// Override a paper-preset config field, KEY=VALUE (repeatable), e.g.
    /// `train.batch_size=8` or `model.vision.image_height=64` (the camera of data
    /// generation, rendering and evaluation follows the model's image size).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Skip `eval_wall_s`, the full default evaluation of the shipped checkpoint
    /// (`cargo xtask eval`'s 6 × 500 episodes and 200 × 30 MC passes; about a minute).
    #[arg(long)]
    no_full_eval: bool,
}

/// Warm-up before timing: at least 3 runs (rounds) and this long.
const WARM_UP_S: f64 = 0.2;

/// Timed runs (rounds) go on past the `--runs` asked for until they span this long, so that
/// sub-millisecond figures rest on hundreds of samples, not a few dozen.
const TIMED_S: f64 = 0.5;

/// Whether a loop that has done `done` runs since `since` may stop: `at_least` runs and
/// `secs` seconds.
fn enough(done: usize, at_least: usize, since: Instant, secs: f64) -> bool {
    done >= at_least && since.elapsed().as_secs_f64() >= secs
}

/// Median wall time of `f` in ms (after a warm-up, at least `runs` runs and [`TIMED_S`]);
/// waits for `dev` (a no-op on the CPU) so asynchronous GPU work is counted.
fn median_ms(dev: &Device, runs: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    let mut m = interleaved_medians_ms(
        runs,
        &mut [&mut || {
            f()?;
            Ok(dev.synchronize()?)
        }],
    )?;
    m.pop().context("no timings")
}

/// Medians (ms) of each of `fs`, run round-robin (warm-up rounds, then at least `runs` timed
/// ones spanning [`TIMED_S`]), so that a change in machine load shifts all of them together.
fn interleaved_medians_ms(
    runs: usize,
    fs: &mut [&mut dyn FnMut() -> Result<()>],
) -> Result<Vec<f64>> {
    let start = Instant::now();
    let mut warm = 0;
    while !enough(warm, 3, start, WARM_UP_S) {
        for f in fs.iter_mut() {
            f()?;
        }
        warm += 1;
    }
    let mut t: Vec<Vec<f64>> = vec![Vec::new(); fs.len()];
    let start = Instant::now();
    while !enough(t[0].len(), runs.max(1), start, TIMED_S) {
        for (f, t) in fs.iter_mut().zip(&mut t) {
            let s = Instant::now();
            f()?;
            t.push(s.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(t.into_iter()
        .map(|mut t| {
            t.sort_by(f64::total_cmp);
            t[t.len() / 2]
        })
        .collect())
}

/// FLOPs of one forward pass of the paper model's convolutions and linear layers (the
/// backward pass is counted as twice the forward).
fn model_flops(cfg: &RunConfig, b: usize) -> f64 {
    let v = &cfg.model.vision;
    let (mut h, mut w, mut c_in) = (v.image_height, v.image_width, v.image_channels + 1);
    let mut f = 0.0;
    for &c in &v.channels {
        let (ho, wo) = (h.div_ceil(2), w.div_ceil(2));
        let px = (ho * wo) as f64;
        f += 2.0 * px * (c * c_in * 9) as f64; // conv1, stride 2
        f += 2.0 * px * (c * c * 9) as f64; // conv2
        f += 2.0 * px * (c * c_in) as f64; // 1×1 shortcut
        (h, w, c_in) = (ho, wo, c);
    }
    f += 2.0 * (v.sentence_dim * v.image_height * v.image_width) as f64;
    let l = &cfg.model.language;
    for &n in &l.widths {
        f += 2.0 * ((l.sentence_len - n + 1) * n * l.embedding_dim * l.filters) as f64;
    }
    f += 2.0 * (cfg.model.hidden * (v.out_dim + 2 * cfg.model.head_hidden)) as f64;
    f += 2.0 * (cfg.model.head_hidden * DOFS * (cfg.model.dmp.basis + 1)) as f64;
    f * b as f64
}

/// Runs `bench`.
pub fn run(a: Args) -> Result<()> {
    // Every input is drawn from one seeded stream, so each run times the same numbers.
    let mut normal = SeededNormal::new(0);
    let dev = a.device.open()?;
    let threads = rayon::current_num_threads();
    let root = workspace_root();
    let cfg_path = root.join("assets/configs/paper.toml");
    let text = std::fs::read_to_string(&cfg_path)
        .with_context(|| format!("cannot read {}", cfg_path.display()))?;
    let mut cfg = RunConfig::from_toml(&text, &cfg_path, &a.set)?;

    // DMP: with candle's matmuls threaded as by default, like its GEMMs alone (the limit).
    let threshold = gemm::get_threading_threshold();
    gemm::set_threading_threshold(gemm::DEFAULT_THREADING_THRESHOLD);
    let mut dmp = Dmp::new(DmpConfig::new(7, 25, 400, 1.0 / 400.0), &dev, DType::F32)?;
    dmp.set_check_finite(false);
    let y0 = normal.var(0f32, 1.0, (256, 7), &dev)?;
    let g = normal.var(0f32, 1.0, (256, 7), &dev)?;
    let wts = normal.var(0f32, 100.0, (256, 7, 25), &dev)?;
    let p = DmpParams::new(
        y0.as_tensor().clone(),
        g.as_tensor().clone(),
        wts.as_tensor().clone(),
    );
    let target = Tensor::zeros((256, 400, 7), DType::F32, &dev)?;
    let dmp_forward_ms = median_ms(&dev, a.runs, || Ok(dmp.rollout(&p).map(|_| ())?))?;
    // Loss forward and the gradients of y0, g and w, through the fused rollout + MSE op
    // (what training uses), interleaved run by run with its two matrix products alone
    // (CPU only), so that their ratio compares timings taken under the same load.
    let mut fused = || -> Result<()> {
        let grads = dmp.rollout_mse(&p, &target, None)?.backward()?;
        for v in [&y0, &g, &wts] {
            anyhow::ensure!(grads.get(v.as_tensor()).is_some(), "missing a DMP gradient");
        }
        Ok(())
    };
    let (dmp_forward_backward_ms, dmp_gemm) = if dev.is_cpu() {
        let mut blocked = || Ok(dmp.rollout_mse_gemms(256, false)?);
        let mut whole = || Ok(dmp.rollout_mse_gemms(256, true)?);
        let m = interleaved_medians_ms(a.runs, &mut [&mut fused, &mut blocked, &mut whole])?;
        (m[0], Some((m[1], m[2])))
    } else {
        (median_ms(&dev, a.runs, fused)?, None)
    };
    let dmp_gemm_ms = dmp_gemm.map(|g| g.0);
    let dmp_gemm_whole_ms = dmp_gemm.map(|g| g.1);
    let dmp_limit_ratio = dmp_gemm_ms.map(|g| dmp_forward_backward_ms / g);
    // The model's work below runs as `train` and `eval` run it (see `matmuls_on_one_thread`).
    gemm::set_threading_threshold(threshold);

    // Data generation (demonstration + render + sentence) and rendering, paper settings.
    let mut data_cfg = DataPreset::paper().config(0);
    data_cfg.camera.width = cfg.model.vision.image_width as u32;
    data_cfg.camera.height = cfg.model.vision.image_height as u32;
    let robot = mpn_sim::Robot::ur5()?;
    let n_demo = 400;
    let t0 = Instant::now();
    (0..n_demo)
        .into_par_iter()
        .map(|i| generate_episode(&data_cfg, &robot, i).map(|_| ()))
        .collect::<mpn_data::Result<Vec<()>>>()?;
    let gen_demos_per_s = n_demo as f64 / t0.elapsed().as_secs_f64();
    let scene = mpn_sim::sample_scene(7, &mpn_sim::SceneSpec::default())?;
    let cam = data_cfg.camera.clone();
    let render_ms = median_ms(&Device::Cpu, a.runs, || {
        std::hint::black_box(mpn_sim::render(&scene, &cam));
        Ok(())
    })?;

    // Training step of the paper model at its batch size, synthetic inputs.
    let language = Language::load(&cfg.language)?;
    let vm = VarMap::new();
    let model = Mpn::new(
        &cfg.model,
        language.embeddings()?.to_device(&dev)?,
        VarBuilder::from_varmap(&vm, DType::F32, &dev),
    )?;
    mpn_nn::seed_init(&vm, cfg.train.seed)?;
    let b = cfg.train.batch_size;
    let (h, w) = (cfg.model.vision.image_height, cfg.model.vision.image_width);
    let demo = normal.randn(0f32, 1.0, (b, cfg.model.dmp.steps, DOFS), &dev)?;
    let batch = Batch {
        input: MpnInput {
            images: normal.randn(0f32, 1.0, (b, 3, h, w), &dev)?,
            tokens: Tensor::ones((b, cfg.model.language.sentence_len), DType::U32, &dev)?,
            start: demo.narrow(1, 0, 1)?.squeeze(1)?.contiguous()?,
        },
        target: demo,
        invalid: None,
    };
    // One optimizer step as the trainer takes it (and as the PyTorch peer times it): the
    // training loss (fused trajectory term + goal term), its backward pass, the global
    // gradient-norm clip and the AdamW update.
    let vars = named_vars(&vm);
    let mut opt = AdamW::new(&vars, cfg.train.adamw.clone())?;
    let step_ms = median_ms(&dev, a.runs.min(10), || {
        let mut grads = mpn_train::loss::loss(&model, &batch, &cfg.train, true, None)?
            .total
            .backward()?;
        opt.clip_and_step(&vars, &mut grads, cfg.train.grad_clip, cfg.train.lr)?;
        Ok(())
    })?;
    let train_samples_per_s = b as f64 / (step_ms / 1e3);
    let train_step_gflops = 3.0 * model_flops(&cfg, b) / (step_ms / 1e3) / 1e9;

    // Reference matmul, on every core (what a matmul reaches on this machine).
    let m = normal.randn(0f32, 1.0, (1024, 1024), &dev)?;
    gemm::set_threading_threshold(gemm::DEFAULT_THREADING_THRESHOLD);
    let mm_ms = median_ms(&dev, a.runs, || Ok(m.matmul(&m).map(|_| ())?));
    gemm::set_threading_threshold(threshold);
    let mm_ms = mm_ms?;
    let matmul_gflops = 2.0 * 1024f64.powi(3) / (mm_ms / 1e3) / 1e9;

    // Evaluation with an untrained paper-preset MPN (MC passes included).
    let tmp = std::env::temp_dir().join(format!("mpn-bench-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    cfg.camera = cam.clone();
    cfg.language.fingerprint = Some(language.fingerprint());
    save_weights(&vm, &tmp.join("model.safetensors"))?;
    std::fs::write(tmp.join("config.json"), serde_json::to_string_pretty(&cfg)?)?;
    let policy = mpn_train::MpnPolicy::load_on(&tmp, &dev)?;
    let opts = EvalOptions {
        episodes: 100,
        mc_samples: 30,
        uncertainty_scenes: Some(50),
        camera: cam,
        conditions: vec![
            EvalCondition::Color,
            EvalCondition::Size,
            EvalCondition::Shape,
        ],
        keep_episodes: false,
        ..EvalOptions::default()
    };
    let report = evaluate(&policy, &opts, &NoProgress)?;
    let episodes = 3 * 100 + 2 * 50;
    let eval_episodes_per_s = episodes as f64 / report.wall_s;
    let _ = std::fs::remove_dir_all(&tmp);

    // The full default evaluation (`cargo xtask eval` with no arguments) of the shipped
    // checkpoint, the figure the evaluation target is stated in.
    let shipped = workspace_root().join("assets/checkpoints/mpn");
    let eval_wall_s = if a.no_full_eval || !shipped.join("model.safetensors").is_file() {
        None
    } else {
        let policy = mpn_train::MpnPolicy::load_on(&shipped, &dev)?;
        let opts = EvalOptions {
            checkpoint: shipped.display().to_string(),
            camera: policy.camera().clone(),
            ..EvalOptions::default()
        };
        Some(evaluate(&policy, &opts, &NoProgress)?.wall_s)
    };

    let out = serde_json::json!({
        "dmp_forward_ms": dmp_forward_ms,
        "dmp_forward_backward_ms": dmp_forward_backward_ms,
        "dmp_gemm_ms": dmp_gemm_ms,
        "dmp_gemm_whole_ms": dmp_gemm_whole_ms,
        "dmp_limit_ratio": dmp_limit_ratio,
        "gen_demos_per_s": gen_demos_per_s,
        "render_ms": render_ms,
        "train_samples_per_s": train_samples_per_s,
        "train_step_gflops": train_step_gflops,
        "matmul_gflops": matmul_gflops,
        "train_vs_matmul": train_step_gflops / matmul_gflops,
        "eval_episodes_per_s": eval_episodes_per_s,
        "eval_wall_s": eval_wall_s,
        "threads": threads,
    });
    print_line(&out.to_string());
    if let Some(Some(path)) = a.json {
        create_parent(&path, "--json")?;
        mpn_data::atomic::write_atomic(&path, format!("{out}\n").as_bytes())
            .with_context(|| format!("--json: cannot write {}", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::Args;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    /// `--json` alone only prints (the issue's `cargo xtask bench --json`); with a value it
    /// names the file, and a flag after it is not taken for one.
    #[test]
    fn json_takes_an_optional_file() {
        for (argv, file) in [
            (&["--json"][..], None),
            (&["--json", "--runs", "3"][..], None),
            (&["--json", "b.json", "--runs", "3"][..], Some("b.json")),
        ] {
            let cli = Cli::try_parse_from(std::iter::once("bench").chain(argv.iter().copied()))
                .unwrap_or_else(|e| panic!("{argv:?}: {e}"));
            let Some(json) = cli.args.json else {
                panic!("{argv:?}: --json not seen")
            };
            assert_eq!(json.as_deref(), file.map(std::path::Path::new), "{argv:?}");
        }
    }
}
