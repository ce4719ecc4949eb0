//! `cargo xtask calibrate`: measure a checkpoint's goal-spread threshold (the 95th
//! percentile over valid commands on calibration scenes) and store it as
//! `calibration.json` beside the weights, so `run` can call a command uncertain.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use mpn_train::calibration::{calibrate, save, Calibration};

use crate::device::DeviceArg;
use crate::eval::{load_policy, resolve_checkpoint};
use crate::util::{parse_seed, print_line, set_threads};

const AFTER_HELP: &str = "\
Calibration scenes have their own seed domain: they never meet training, validation or
evaluation scenes. Each gives one valid command and one naming an absent bowl kind; the
threshold is the 95th percentile of the valid commands' goal spreads, so about 5 % of valid
commands are flagged, and calibration.json records how many invalid ones exceed it.
`cargo xtask train` calibrates its checkpoints when it finishes.

Examples:
  cargo xtask calibrate --checkpoint runs/quick/best
  cargo xtask calibrate --checkpoint assets/checkpoints/mpn --scenes 400";

/// Arguments of `calibrate`.
#[derive(clap::Args, Clone, Debug)]
#[command(after_long_help = AFTER_HELP)]
pub struct Args {
    /// Checkpoint directory (default: as for `eval`).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Calibration scenes.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(10..))]
    pub scenes: u64,
    /// MC-dropout passes per command.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(2..))]
    pub mc_samples: u64,
    /// Seed of the calibration scenes (0…2^64−1; use the training dataset's).
    #[arg(long, default_value_t = 0, value_parser = parse_seed, allow_negative_numbers = true)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Tensor device of the model: cpu, or cuda (needs a build with `--features cuda`).
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    pub device: DeviceArg,
}

/// Calibrates the checkpoint in `dir` and writes its `calibration.json`.
pub fn calibrate_dir(
    dir: &Path,
    scenes: usize,
    mc_samples: usize,
    seed: u64,
    device: DeviceArg,
) -> Result<Calibration> {
    let policy = load_policy(dir, device)?;
    let c = calibrate(&policy, &policy.camera(), scenes, mc_samples, seed)
        .with_context(|| format!("calibrating {}", dir.display()))?;
    save(dir, &c).with_context(|| format!("writing the calibration of {}", dir.display()))?;
    eprintln!(
        "{}: goal-spread threshold {:.4} rad (p95 of {} valid commands); {:.0} % of invalid commands above it",
        dir.display(),
        c.goal_std_threshold,
        c.scenes,
        100.0 * c.invalid_above
    );
    Ok(c)
}

/// The seed of the dataset in `dir` (0 when its manifest cannot be read): calibration
/// scenes use it, like evaluation scenes, so they never meet its training scenes.
pub fn dataset_seed(dir: &Path) -> u64 {
    std::fs::read(dir.join("manifest.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|v| v["config"]["seed"].as_u64())
        .unwrap_or(0)
}

/// Runs `calibrate`.
pub fn run(args: Args) -> Result<()> {
    set_threads(args.threads)?;
    let dir = resolve_checkpoint(args.checkpoint.as_deref())?;
    let c = calibrate_dir(
        &dir,
        args.scenes as usize,
        args.mc_samples as usize,
        args.seed,
        args.device,
    )?;
    print_line(&serde_json::to_string(&c)?);
    Ok(())
}
