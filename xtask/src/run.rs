//! `cargo xtask run`: execute one typed command in a seeded scene with a trained policy.

use std::path::PathBuf;

use anyhow::{Context, Result};
use mpn_eval::{
    rollout_gif, run_command_with, scene_figure, trajectory_figure, CommandOptions, CommandOutcome,
    SceneInfo, SceneMarks,
};
use mpn_sim::{sample_scene, CameraConfig, Robot, MAX_BOWLS};

use crate::device::DeviceArg;
use crate::eval::{load_policy, resolve_checkpoint};
use crate::scene::{print_bowls, spec};
use crate::util::{print_line, set_threads};

/// The long help: how a command is read, the words the model knows, examples.
fn after_help() -> String {
    use mpn_data::instruct::{color_words, shape_words, size_words, NOUNS};
    use mpn_sim::{Color, Shape, Size};
    let list = |name: &str, words: Vec<&str>| format!("  {name:<7} {}", words.join(", "));
    let mut known = Vec::new();
    for c in Color::ALL {
        known.push(list(c.name(), color_words(c).words().collect()));
    }
    for s in Size::ALL {
        known.push(list(s.name(), size_words(s).words().collect()));
    }
    for s in Shape::ALL {
        known.push(list(s.name(), shape_words(s).words().collect()));
    }
    known.push(list("bowl", NOUNS.words().collect()));
    let lex = mpn_lexicon::GroundedLexicon::shipped();
    let count = |f: &dyn Fn(&mpn_lexicon::GroundedEntry) -> bool| {
        lex.words().filter(|w| lex.get(w).is_some_and(f)).count()
    };
    format!(
        "\
The model reads English only. The scene is `cargo xtask scene --seed N [--bowls K]`'s. The
sentence is lowercased and punctuation becomes spaces; it must name a bowl (a colour, size or
shape word, or a container noun). Words it was trained on, per feature:
{}
It also knows {} colour names (XKCD colour survey, e.g. teal, maroon, lavender), {} size
words and {} shape words (WordNet: enormous, teeny, circular, oblong, …), and reads a word
one typo away from a known word as that word (reported as `corrected_words`). Adjectives of
the carried object (\"the red cube\") do not count as bowl features.

Feedback (stderr, and the JSON keys in brackets): typos read as another word
[corrected_words]; words past the model's sentence length, which it cannot read
[dropped_words]; unknown words where a bowl feature would be, with near known words
[unknown_feature_words]; how each feature word was read [named.words]; and the goal spread
(std of the goal over --mc-samples dropout passes, rad) against the checkpoint's calibrated
threshold (95th percentile over valid commands, calibration.json) [goal_std,
spread_threshold, uncertain]. With --refuse-uncertain an uncertain command is not executed
and the exit status is 3. Empty sentences, control characters and sentences over 64 words
are refused with an error.

JSON: {{\"landed_in\": index|null, \"landing_xy\": [x, y], \"goal_std\": …, \"success\": …,
\"matching_bowls\": […], \"trajectory\": [[7 joints], …], \"bowls\": […], …}}
(docs/evaluation.md).

Examples:
  cargo xtask run --seed 7 --sentence \"put the cube in the red bowl\"
  cargo xtask run --seed 7 --bowls 6 --sentence \"drop it into the big square bowl\" --json --out /tmp/run",
        known.join("\n"),
        count(&|e| e.lab.is_some()),
        count(&|e| e.size.is_some()),
        count(&|e| e.shape.is_some()),
    )
}

/// Exit status of a command refused with `--refuse-uncertain`.
pub const EXIT_REFUSED: u8 = 3;

/// Arguments of `run`.
#[derive(clap::Args, Clone, Debug)]
#[command(after_long_help = after_help())]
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
    /// Do not move when the goal spread exceeds the checkpoint's calibrated threshold
    /// (exit status 3).
    #[arg(long)]
    pub refuse_uncertain: bool,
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

/// Runs `run`; `Ok(false)` when the command was refused as uncertain.
pub fn run(args: Args) -> Result<bool> {
    set_threads(args.threads)?;
    let scene = sample_scene(args.seed, &spec(args.bowls))
        .with_context(|| format!("cannot sample a scene from seed {}", args.seed))?;
    let checkpoint = resolve_checkpoint(args.checkpoint.as_deref())?;
    let policy = load_policy(&checkpoint, args.device)?;
    let camera: CameraConfig = policy.camera().clone();
    let robot = Robot::ur5()?;
    let opts = CommandOptions {
        mc_samples: args.mc_samples,
        refuse_uncertain: args.refuse_uncertain,
    };
    let out = run_command_with(&policy, &robot, &scene, &camera, &args.sentence, &opts)
        .context("cannot run the command")?;
    feedback(&out);
    if args.json {
        print_line(&serde_json::to_string(&out)?);
    } else {
        print_text(&out, &scene, args.seed);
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
    Ok(!out.refused)
}

/// The human-readable result.
fn print_text(out: &CommandOutcome, scene: &mpn_sim::Scene, seed: u64) {
    print_line(&format!("scene seed {seed} ({} bowls):", scene.bowls.len()));
    print_bowls(&SceneInfo::of(scene));
    print_line(&format!("command: \"{}\"", out.sentence));
    print_line(&format!(
        "bowls fitting the words: {:?}",
        out.matching_bowls
    ));
    let line = match (
        out.refused,
        out.landed_in,
        out.failure.as_deref(),
        out.landing_xy,
    ) {
        (true, ..) => "not executed: the model is unsure what the command means".to_string(),
        (_, Some(i), _, _) => format!("the cube landed in bowl {i}"),
        (_, None, Some("missed_bowls"), Some([x, y])) => {
            format!("the cube rests outside every bowl at ({x:.3}, {y:.3}) m")
        }
        (_, None, ..) => format!(
            "the cube did not land: {}",
            out.failure_detail.as_deref().unwrap_or("unknown reason")
        ),
    };
    print_line(&line);
    if let Some(ok) = out.success {
        print_line(&format!("success (landed in the one fitting bowl): {ok}"));
    }
    if let Some(s) = out.goal_std {
        let verdict = match (out.spread_threshold, out.uncertain) {
            (Some(t), Some(true)) => format!(" > threshold {t:.4}: uncertain"),
            (Some(t), _) => format!(" ≤ threshold {t:.4}: confident"),
            _ => " (no calibrated threshold: run `cargo xtask calibrate`)".to_string(),
        };
        print_line(&format!(
            "goal spread over {} passes: {s:.4} rad{verdict}",
            out.mc_samples
        ));
    }
}

/// Warnings on stderr: what the model did not read as typed, and why the bowls fit.
fn feedback(out: &CommandOutcome) {
    for c in &out.corrected_words {
        eprintln!("note: read \"{}\" as \"{}\" (typo)", c.from, c.to);
    }
    if !out.dropped_words.is_empty() {
        eprintln!(
            "warning: the command is longer than the model reads; it ignored the last {} words: \"{}\"",
            out.dropped_words.len(),
            out.dropped_words.join(" ")
        );
    }
    for u in &out.unknown_feature_words {
        let near = if u.near.is_empty() {
            String::new()
        } else {
            format!("; did you mean {}?", u.near.join(", "))
        };
        eprintln!(
            "warning: \"{}\" stands where a bowl feature would, but the model does not know it{near}",
            u.word
        );
    }
    let other_unknown: Vec<&String> = out
        .unknown_words
        .iter()
        .filter(|w| !out.unknown_feature_words.iter().any(|u| &u.word == *w))
        .collect();
    if !other_unknown.is_empty() {
        eprintln!(
            "note: words the model does not know (it ignores them): {}",
            other_unknown
                .iter()
                .map(|w| w.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    for r in out.named.words.iter().filter(|r| r.values.len() > 1) {
        eprintln!(
            "note: \"{}\" lies between the bowl colours {}",
            r.word,
            r.values.join(" and ")
        );
    }
    if !out.named.object_words.is_empty() {
        eprintln!(
            "note: {} describe the carried cube, not a bowl",
            out.named.object_words.join(", ")
        );
    }
    if !out.unknown_feature_words.is_empty() {
        eprintln!("note: with an unknown feature word the fitting bowls are not known");
    } else if out.matching_bowls.is_empty() {
        eprintln!("warning: no bowl in this scene fits \"{}\"", out.sentence);
    } else if out.matching_bowls.len() > 1 {
        eprintln!(
            "note: several bowls fit \"{}\": {:?}",
            out.sentence, out.matching_bowls
        );
    }
    if out.uncertain == Some(true) {
        eprintln!("warning: the goal spread is above the calibrated threshold: the model is unsure (the command may name no bowl on the table, or be ambiguous)");
    }
}
