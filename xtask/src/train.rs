//! `cargo xtask train`: train an MPN from a TOML preset, generating the preset's dataset
//! first when `--data` is not given.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use mpn_train::{train_on, RunConfig, TrainOptions};

use crate::device::DeviceArg;
use crate::util::{set_threads, workspace_root, Bar};

const AFTER_HELP: &str = "\
Presets live in assets/configs/{tiny,quick,paper}.toml; every field can be overridden with
--set (dotted path = TOML value), e.g. --set train.lr=3e-4 --set model.dropout=0.2.

The run directory gets config.json, model.safetensors (latest), best/model.safetensors (best
validation loss), optimizer.safetensors + state.json (for --resume), metrics.jsonl (one line
per epoch) and loss.png. Every file is replaced atomically after each epoch, so a killed run
resumes from its last completed epoch with --resume.

Examples:
  cargo xtask train --preset tiny --epochs 2
  cargo xtask train --preset quick --data data/quick --out runs/quick
  cargo xtask train --preset quick --out runs/quick --resume";

/// Arguments of `train`.
#[derive(clap::Args, Clone, Debug)]
#[command(after_long_help = AFTER_HELP)]
pub struct Args {
    /// Hyperparameter preset (assets/configs/<preset>.toml) and dataset preset
    /// (`paper-original`, the paper's own design, trains on the `paper` data).
    #[arg(long, default_value = "quick", value_parser = ["tiny", "quick", "paper", "paper-original"])]
    pub preset: String,
    /// A TOML config to use instead of the preset's file.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Dataset directory; default: generate (or reuse) data/<preset>.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Run directory; default runs/<preset>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Override train.epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Worker threads for tensor math and data generation (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Override any config field: KEY=VALUE with a dotted key (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Tensor device of the model: cpu, or cuda (needs a build with `--features cuda`).
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    pub device: DeviceArg,
    /// Calibration scenes for the finished checkpoints' goal-spread threshold (0: skip;
    /// see `cargo xtask calibrate`).
    #[arg(long, default_value_t = 200)]
    pub calibration_scenes: usize,
}

/// Loads the run config for `args` (preset file or --config, plus overrides).
pub fn load_config(args: &Args) -> Result<RunConfig> {
    let path = args.config.clone().unwrap_or_else(|| {
        workspace_root()
            .join("assets/configs")
            .join(format!("{}.toml", args.preset))
    });
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read config {}", path.display()))?;
    let mut overrides = args.set.clone();
    if let Some(e) = args.epochs {
        overrides.push(format!("train.epochs={e}"));
    }
    Ok(RunConfig::from_toml(&text, &path, &overrides)?)
}

/// The dataset preset a training preset trains on (`paper-original` uses the paper's data).
pub fn data_preset(preset: &str) -> &str {
    match preset {
        "paper-original" => "paper",
        p => p,
    }
}

/// Generates the preset's dataset (seed 0) into `dir`, or resumes/verifies it there:
/// generation skips complete, checksum-verified shards.
pub fn ensure_dataset(preset: &str, dir: &Path, quiet: bool) -> Result<()> {
    use mpn_data::{generate, DataPreset, GenOptions};
    let config = DataPreset::by_name(preset)?.config(0);
    let bar = Bar::new(quiet, "episodes");
    eprintln!("dataset: {} (preset {preset}, seed 0)", dir.display());
    generate(
        dir,
        &GenOptions {
            config,
            shard: None,
            force: false,
        },
        &bar,
    )
    .with_context(|| format!("cannot generate the {preset} dataset in {}", dir.display()))?;
    bar.finish();
    Ok(())
}

/// Runs `train`; returns the run directory.
pub fn run_train(args: Args) -> Result<PathBuf> {
    set_threads(args.threads)?;
    let device = args.device.open()?;
    let cfg = load_config(&args)?;
    let data = match &args.data {
        Some(d) => d.clone(),
        None => {
            let preset = data_preset(&args.preset);
            let dir = workspace_root().join("data").join(preset);
            ensure_dataset(preset, &dir, args.quiet)?;
            dir
        }
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| workspace_root().join("runs").join(&args.preset));
    let loaded = mpn_train::data::load_training_data(&data, &cfg.language)
        .with_context(|| format!("cannot load the dataset in {}", data.display()))?;
    let mut cfg = cfg;
    cfg.camera = loaded.camera.clone();
    cfg.language.fingerprint = Some(loaded.fingerprint.clone());
    anyhow::ensure!(
        loaded.steps == cfg.model.dmp.steps,
        "the dataset has T = {} steps but the config's model.dmp.steps = {}",
        loaded.steps,
        cfg.model.dmp.steps
    );
    let embeddings = loaded.embeddings.clone();
    let dim = embeddings.dims().get(1).copied().unwrap_or(0);
    anyhow::ensure!(
        dim == cfg.model.language.embedding_dim,
        "language.vectors = {:?} gives {dim}-d word vectors but model.language.embedding_dim = {} \
         (GloVe 50d: 50, grounded: 62)",
        cfg.language.vectors,
        cfg.model.language.embedding_dim
    );
    eprintln!(
        "training on {} ({} train / {} validation episodes) → {}",
        data.display(),
        loaded.train.len(),
        loaded.validation.len(),
        out.display()
    );
    let bar = Bar::new(args.quiet, "steps");
    let summary = train_on(
        &cfg,
        &loaded.train,
        &loaded.validation,
        Some(loaded.data_ref.clone()),
        TrainOptions {
            out: &out,
            resume: args.resume,
            embeddings,
            progress: &bar,
            on_step: None,
            max_epochs_now: None,
        },
        &device,
    )?;
    bar.finish();
    if args.calibration_scenes > 0 {
        let seed = crate::calibrate::dataset_seed(&data);
        for dir in [out.join("best"), out.clone()] {
            if dir.join("model.safetensors").is_file() {
                crate::calibrate::calibrate_dir(
                    &dir,
                    args.calibration_scenes,
                    30,
                    seed,
                    args.device,
                )?;
            }
        }
    }
    crate::util::print_line(&serde_json::to_string(&summary)?);
    if let Some(why) = &summary.stopped_early {
        eprintln!("stopped early: {why}");
    }
    Ok(out)
}

/// Runs `train`.
pub fn run(args: Args) -> Result<()> {
    run_train(args).map(|_| ())
}
