//! `cargo xtask scene`: print (and optionally draw) the scene a seed makes.

use std::path::PathBuf;

use anyhow::{Context, Result};
use mpn_eval::{scene_figure, SceneInfo, SceneMarks};
use mpn_sim::{sample_scene, CameraConfig, SceneSpec, MAX_BOWLS};

use crate::util::{create_parent, parse_seed, print_line};

const AFTER_HELP: &str = "\
Any u64 (0…2^64−1) is a valid seed; the same seed (and --bowls) always gives the same scene. Without
--bowls the count is drawn from 3-5 like training scenes; --bowls K fixes it (1-6).
Bowl coordinates are metres in the robot base frame (x forward, y left), yaw in radians.
`target` is the bowl the sampler picked (what a generated command would name).
--out writes PNG only (the name must end in .png); missing folders are created.

Examples:
  cargo xtask scene --seed 7
  cargo xtask scene --seed 7 --bowls 6 --json
  cargo xtask scene --seed 7 --out scene.png";

/// Arguments of `scene`.
#[derive(clap::Args, Clone, Debug)]
#[command(after_long_help = AFTER_HELP)]
pub struct Args {
    /// Scene seed (0…2^64−1).
    #[arg(long, value_parser = parse_seed, allow_negative_numbers = true)]
    pub seed: u64,
    /// Exact number of bowls, 1-6 (default: drawn from 3-5).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=MAX_BOWLS as u64))]
    pub bowls: Option<u64>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also write a PNG of the scene (bowl indices at the bowls) to this file (*.png;
    /// missing folders are created).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Image size of --out, pixels.
    #[arg(long, default_value_t = 384, value_parser = clap::value_parser!(u32).range(32..=2048))]
    pub size: u32,
}

/// The scene spec for `--bowls`.
pub(crate) fn spec(bowls: Option<u64>) -> SceneSpec {
    match bowls {
        Some(k) => SceneSpec {
            bowls: k as usize..=k as usize,
            condition: None,
        },
        None => SceneSpec::default(),
    }
}

/// Prints the bowls of `info` as a table.
pub(crate) fn print_bowls(info: &SceneInfo) {
    print_line(&format!(
        "{:>5}  {:<22} {:>7} {:>7} {:>8}",
        "index", "kind", "x (m)", "y (m)", "yaw (°)"
    ));
    for b in &info.bowls {
        let kind = format!("{} {} {}", b.size.name(), b.color.name(), b.shape.name());
        print_line(&format!(
            "{:>5}  {:<22} {:>7.3} {:>7.3} {:>8.1}",
            b.index,
            kind,
            b.x,
            b.y,
            b.yaw.to_degrees()
        ));
    }
}

/// Runs `scene`.
pub fn run(args: Args) -> Result<()> {
    if let Some(out) = &args.out {
        // Before any work: a wrong name or an uncreatable folder fails at once.
        mpn_eval::plot::check_extension(out, "png").context("--out")?;
        create_parent(out, "--out")?;
    }
    let scene = sample_scene(args.seed, &spec(args.bowls))
        .with_context(|| format!("cannot sample a scene from seed {}", args.seed))?;
    let info = SceneInfo::of(&scene);
    if args.json {
        print_line(&serde_json::to_string(&info)?);
    } else {
        print_line(&format!(
            "scene seed {}: {} bowls, sampled target {}, start joints [{}] rad",
            info.seed,
            info.bowls.len(),
            info.target,
            info.start_joints
                .iter()
                .map(|q| format!("{q:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        print_bowls(&info);
    }
    if let Some(out) = &args.out {
        let camera = CameraConfig {
            width: args.size,
            height: args.size,
            ..CameraConfig::default()
        };
        scene_figure(
            out,
            &scene,
            &camera,
            &SceneMarks::default(),
            &[format!("scene seed {}", args.seed)],
        )
        .with_context(|| format!("cannot write {}", out.display()))?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}
