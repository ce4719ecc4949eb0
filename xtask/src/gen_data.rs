//! `cargo xtask gen-data`: generate a dataset (scenes → scripted demonstrations → images →
//! sentences) into safetensors shards, or merge the parts of a sharded generation.

use std::path::PathBuf;

use anyhow::Context;
use mpn_data::{generate, merge, DataPreset, GenOptions, GenReport};

use crate::util::{parse_seed, parse_shard, Bar};

const AFTER_HELP: &str = "\
Presets (train + validation episodes, image size, episodes per shard):
  tiny    56 + 8           64x64   16     tests and CI
  quick   20,000 + 1,000   96x96   1,000  a first model in minutes
  paper   20,000 + 2,000   96x96   1,000  the paper's data size

Episode i depends only on (--seed, i) and the preset, so parts generated anywhere merge into
the same bytes. Rerunning a command resumes: complete, checksum-verified shards are skipped.
Worker threads: all cores (set RAYON_NUM_THREADS to limit).

Examples:
  cargo xtask gen-data --preset tiny --out data/tiny
  cargo xtask gen-data --preset paper --out data/paper --shard 0/4   # on machine 0 (… 3)
  cargo xtask gen-data --merge part0 part1 part2 part3 --out data/paper
  cargo xtask gen-data --preset paper --out data/paper               # or: all parts in one dir,
                                                                     # then this writes the manifest

Format: docs/dataset.md.";

/// Arguments of `gen-data`.
#[derive(clap::Args)]
#[command(after_long_help = AFTER_HELP)]
pub struct Args {
    /// Dataset recipe: tiny, quick or paper (see below).
    #[arg(long, value_parser = DataPreset::NAMES, required_unless_present = "merge")]
    preset: Option<String>,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Total episodes (train + validation) instead of the preset's; the validation share
    /// stays the preset's fraction unless --validation is given.
    #[arg(long)]
    episodes: Option<usize>,
    /// Validation episodes among --episodes.
    #[arg(long, requires = "episodes")]
    validation: Option<usize>,
    /// Image height = width in pixels instead of the preset's (e.g. 64 or 128 for the
    /// resolution ablation; train a model whose `model.vision.image_*` match).
    #[arg(long, value_name = "PIXELS", value_parser = clap::value_parser!(u32).range(8..=512))]
    image_size: Option<u32>,
    /// Scripted demonstrator instead of the preset's `hold` (open, then stay: the trajectory
    /// ends at the release pose): `retreat` (open, then lift 8 cm; the datasets before it).
    #[arg(long, value_name = "NAME", value_parser = mpn_sim::DemoConfig::NAMES)]
    demonstrator: Option<String>,
    /// Dataset seed (0…2^64−1).
    #[arg(long, default_value_t = 0, value_parser = parse_seed, allow_negative_numbers = true)]
    seed: u64,
    /// Generate only part I of N: the shards k with k % N == I. Each part writes its
    /// shards and shard records; the part that completes the set writes the manifest.
    #[arg(long, value_name = "I/N", value_parser = parse_shard)]
    shard: Option<(usize, usize)>,
    /// Replace a different dataset found in --out (deletes only dataset files).
    #[arg(long)]
    force: bool,
    /// Merge the shards of these part directories into --out and write the manifest
    /// (instead of generating).
    #[arg(long, value_name = "DIR", num_args = 1.., conflicts_with_all = ["preset", "episodes", "validation", "shard", "image_size", "demonstrator"])]
    merge: Vec<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

fn print_report(r: &GenReport, out: &std::path::Path) {
    let rate = if r.seconds > 0.0 {
        r.episodes_generated as f64 / r.seconds
    } else {
        0.0
    };
    eprintln!(
        "{}: {} of {} shards written ({} episodes, {} resampled) in {:.1} s ({:.1} episodes/s); {} already complete",
        out.display(),
        r.generated.len(),
        r.shards_total,
        r.episodes_generated,
        r.resampled,
        r.seconds,
        rate,
        r.skipped.len()
    );
    if r.manifest_written {
        eprintln!("{}: dataset complete, manifest.json written", out.display());
    } else {
        eprintln!(
            "{}: shards {:?} still missing (other parts); no manifest yet",
            out.display(),
            r.missing
        );
    }
}

/// Runs `gen-data`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !args.merge.is_empty() {
        let r = merge(&args.merge, &args.out, args.force)
            .with_context(|| format!("merging into {}", args.out.display()))?;
        print_report(&r, &args.out);
        return Ok(());
    }
    let name = args.preset.as_deref().unwrap_or("tiny");
    let mut preset = DataPreset::by_name(name)?;
    if let Some(n) = args.episodes {
        preset = preset.with_episodes(n, args.validation)?;
    }
    if let Some(px) = args.image_size {
        preset.image_size = px;
    }
    if let Some(d) = &args.demonstrator {
        preset.demo = mpn_sim::DemoConfig::by_name(d)?;
    }
    let opts = GenOptions {
        config: preset.config(args.seed),
        shard: args.shard,
        force: args.force,
    };
    let bar = Bar::new(args.quiet, "episodes");
    let r = generate(&args.out, &opts, &bar)
        .with_context(|| format!("generating into {}", args.out.display()))?;
    bar.finish();
    print_report(&r, &args.out);
    Ok(())
}
