//! `cargo xtask run`: execute one typed command in a seeded scene with a trained policy.

use std::path::PathBuf;

use anyhow::{Context, Result};
use mpn_eval::{rollout_gif, run_command, scene_figure, trajectory_figure, SceneInfo, SceneMarks};
use mpn_sim::{sample_scene, CameraConfig, Robot, MAX_BOWLS};

use crate::device::DeviceArg;
use crate::eval::{load_policy, resolve_checkpoint};
use crate::scene::{print_bowls, spec};
use crate::util::set_threads;

const AFTER_HELP: &str = "\
The scene is `cargo xtask scene --seed N [--bowls K]`'s. The sentence is lowercased and
punctuation becomes spaces; it must name a bowl (a colour, size or shape word, or a container
noun such as bowl/basin/dish). Words outside the vocabulary are reported (stderr and JSON
`unknown_words`), not fatal. A command whose features fit no bowl on the table still runs:
its goal spread (`goal_std`, std of the goal over --mc-samples dropout passes, rad) shows
the model's doubt. Empty or whitespace-only sentences, control characters and sentences
over 64 words are refused with an error.

JSON: {\"landed_in\": index|null, \"landing_xy\": [x, y], \"goal_std\": …, \"success\": …,
\"matching_bowls\": […], \"unknown_words\": […], \"bowls\": […], …} (docs/evaluation.md).

Examples:
  cargo xtask run --seed 7 --sentence \"put the cube in the red bowl\"
  cargo xtask run --seed 7 --bowls 6 --sentence \"drop it into the big square bowl\" --json --out /tmp/run";

/// Arguments of `run`.
#[derive(clap::Args, Clone, Debug)]
#[command(after_long_help = AFTER_HELP)]
pub struct Args {
    /// Checkpoint directory (default: as for `eval`).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Scene seed (any u64).
    #[arg(long)]
    pub seed: u64,
    /// Exact number of bowls, 1-6 (default: drawn from 3-5).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=MAX_BOWLS as u64))]
    pub bowls: Option<u64>,
    /// The command.
    #[arg(long)]
    pub sentence: String,
    /// Stochastic forward passes for the goal spread (0: none).
    #[arg(long, default_value_t = 30)]
    pub mc_samples: usize,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write scene.png, trajectory.png and rollout.gif into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Tensor device of the model: cpu, or cuda (needs a build with `--features cuda`).
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    pub device: DeviceArg,
}

/// Runs `run`.
pub fn run(args: Args) -> Result<()> {
    set_threads(args.threads)?;
    let scene = sample_scene(args.seed, &spec(args.bowls))
        .with_context(|| format!("cannot sample a scene from seed {}", args.seed))?;
    let checkpoint = resolve_checkpoint(args.checkpoint.as_deref())?;
    let policy = load_policy(&checkpoint, args.device)?;
    let camera: CameraConfig = policy.camera().clone();
    let robot = Robot::ur5()?;
    let out = run_command(
        &policy,
        &robot,
        &scene,
        &camera,
        &args.sentence,
        args.mc_samples,
    )
    .context("cannot run the command")?;
    if !out.unknown_words.is_empty() {
        eprintln!(
            "warning: words outside the vocabulary (ignored by the model): {}",
            out.unknown_words.join(", ")
        );
    }
    if out.matching_bowls.is_empty() {
        eprintln!("warning: no bowl in this scene fits \"{}\"", out.sentence);
    } else if out.matching_bowls.len() > 1 {
        eprintln!(
            "note: several bowls fit \"{}\": {:?}",
            out.sentence, out.matching_bowls
        );
    }
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!("scene seed {} ({} bowls):", args.seed, scene.bowls.len());
        print_bowls(&SceneInfo::of(&scene));
        println!("command: \"{}\"", out.sentence);
        println!("bowls fitting the words: {:?}", out.matching_bowls);
        match (out.landed_in, out.failure.as_deref(), out.landing_xy) {
            (Some(i), _, _) => println!("the cube landed in bowl {i}"),
            (None, Some("missed_bowls"), Some([x, y])) => {
                println!("the cube rests outside every bowl at ({x:.3}, {y:.3}) m")
            }
            (None, _, _) => println!(
                "the cube did not land: {}",
                out.failure_detail.as_deref().unwrap_or("unknown reason")
            ),
        }
        if let Some(ok) = out.success {
            println!("success (landed in the one fitting bowl): {ok}");
        }
        if let Some(s) = out.goal_std {
            println!("goal spread over {} passes: {s:.4} rad", out.mc_samples);
        }
    }
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let big = CameraConfig {
            width: 384,
            height: 384,
            ..camera.clone()
        };
        let outcome = out.outcome.as_ref();
        let marks = SceneMarks {
            target: out.intended,
            landing: outcome.map(|o| o.landing),
        };
        let status = match (out.landed_in, out.success) {
            (Some(i), Some(true)) => format!("landed in bowl {i} (success)"),
            (Some(i), _) => format!("landed in bowl {i}"),
            (None, _) => out
                .failure_detail
                .clone()
                .unwrap_or_else(|| "did not land".into()),
        };
        let caption = [
            format!("\"{}\"", out.sentence),
            format!(
                "seed {}: {status}; goal spread {}",
                args.seed,
                out.goal_std
                    .map(|s| format!("{s:.4} rad"))
                    .unwrap_or_else(|| "–".into())
            ),
        ];
        let p = dir.join("scene.png");
        scene_figure(&p, &scene, &big, &marks, &caption)
            .with_context(|| format!("cannot write {}", p.display()))?;
        let p = dir.join("trajectory.png");
        trajectory_figure(&p, &out.trajectory, out.dt, Some(out.goal), &out.sentence)
            .with_context(|| format!("cannot write {}", p.display()))?;
        if let Some(o) = outcome {
            let p = dir.join("rollout.gif");
            rollout_gif(&p, &robot, &scene, &out.trajectory, out.dt, o, 256)
                .with_context(|| format!("cannot write {}", p.display()))?;
        }
        eprintln!(
            "wrote {}/{{scene.png, trajectory.png, rollout.gif}}",
            dir.display()
        );
    }
    Ok(())
}
