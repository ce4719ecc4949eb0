//! `cargo xtask run`: execute one typed command in a seeded scene with a trained policy.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use mpn_eval::{
    rollout_gif, run_command_with, scenario, scene_figure, trajectory_figure, CommandOptions,
    CommandOutcome, EvalCondition, EvalOptions, SceneInfo, SceneMarks,
};
use mpn_sim::{sample_scene, CameraConfig, Robot, Scene, MAX_BOWLS};

use crate::device::DeviceArg;
use crate::eval::{load_policy, parse_condition, resolve_checkpoint};
use crate::scene::{print_bowls, spec};
use crate::util::{parse_seed, print_line, set_threads};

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
Two ways to pick the scene:
  --seed N [--bowls K]              the scene of `cargo xtask scene --seed N [--bowls K]`;
                                    --sentence is required.
  --condition C --index I --seed S  evaluation episode I of condition C at evaluation seed S
                                    (`cargo xtask eval --seed S`; the fields of an eval.json
                                    episode record and report.md's replay lines): exactly its
                                    scene and, unless --sentence overrides it, its command.
                                    Conditions: color, size, shape, heldout_words, typos,
                                    six_bowls. --bowls does not apply.

The model reads English only. The sentence is lowercased and punctuation becomes spaces; it must name a bowl (a colour, size or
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
\"matching_bowls\": […], \"trajectory\": [[7 joints], …], \"bowls\": […], …}}, plus
\"replay\": {{\"condition\", \"index\", \"eval_seed\", \"scene_seed\", \"sentence\"}} with
--condition (docs/evaluation.md).

--out DIR (created if missing) gets scene.png (the scene camera's view, target ringed, bowl
numbers, command and outcome), trajectory.png and rollout.gif (the same view, animated).

Examples:
  cargo xtask run --seed 7 --sentence \"put the cube in the green bowl\"
  cargo xtask run --seed 7 --bowls 6 --sentence \"drop it into the big square bowl\" --json --out /tmp/run
  cargo xtask run --condition shape --index 3 --seed 0 --out /tmp/shape-3",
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
    /// Scene seed (0…2^64−1); with --condition, the evaluation seed.
    #[arg(long, value_parser = parse_seed, allow_negative_numbers = true)]
    pub seed: u64,
    /// Replay an evaluation episode of this condition (with --index; --seed is then the
    /// evaluation seed).
    #[arg(long, value_parser = parse_condition, requires = "index", conflicts_with = "bowls")]
    pub condition: Option<EvalCondition>,
    /// Index of the evaluation episode within --condition.
    #[arg(long, requires = "condition", value_parser = parse_index, allow_negative_numbers = true)]
    pub index: Option<u64>,
    /// Exact number of bowls, 1-6 (default: drawn from 3-5).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=MAX_BOWLS as u64))]
    pub bowls: Option<u64>,
    /// The command (default with --condition: the episode's own).
    #[arg(long, required_unless_present = "condition")]
    pub sentence: Option<String>,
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
    /// Write scene.png, trajectory.png and rollout.gif into this directory (created if
    /// missing).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Tensor device of the model: cpu, or cuda (needs a build with `--features cuda`).
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    pub device: DeviceArg,
}

fn parse_index(s: &str) -> std::result::Result<u64, String> {
    s.trim()
        .parse()
        .map_err(|_| format!("`{s}` is not an episode index: indices are 0, 1, 2, …"))
}

/// The evaluation episode a run replays.
struct Replay {
    condition: EvalCondition,
    index: u64,
    eval_seed: u64,
    /// The episode's own command.
    sentence: String,
}

/// The scene, the command and (with --condition) the replayed episode that `args` name.
fn pick(args: &Args, robot: &Robot) -> Result<(Scene, String, Option<Replay>)> {
    let Some(condition) = args.condition else {
        let scene = sample_scene(args.seed, &spec(args.bowls))
            .with_context(|| format!("cannot sample a scene from seed {}", args.seed))?;
        let sentence = args.sentence.clone().context("--sentence is required")?;
        return Ok((scene, sentence, None));
    };
    let index = args.index.context("--index is required with --condition")?;
    let demo = EvalOptions::default().demo;
    let s = scenario(condition, args.seed, index, &demo, robot).with_context(|| {
        format!(
            "cannot rebuild evaluation episode {condition} #{index} of seed {}",
            args.seed
        )
    })?;
    let replay = Replay {
        condition,
        index,
        eval_seed: args.seed,
        sentence: s.instruction.text.clone(),
    };
    let sentence = args
        .sentence
        .clone()
        .unwrap_or_else(|| replay.sentence.clone());
    Ok((s.scene, sentence, Some(replay)))
}

/// `--out` must be a folder: a picture's name there is a mistake, not a wish.
fn check_out_dir(dir: &std::path::Path) -> Result<()> {
    let ext = dir.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ["png", "gif", "jpg", "jpeg", "bmp", "webp", "tif", "tiff"]
        .iter()
        .any(|e| ext.eq_ignore_ascii_case(e))
    {
        bail!(
            "--out {}: --out names a folder, which gets scene.png, trajectory.png and \
             rollout.gif; pass a folder name (e.g. out/)",
            dir.display()
        );
    }
    if dir.is_file() {
        bail!("--out {}: is a file; --out names a folder", dir.display());
    }
    Ok(())
}

/// Runs `run`; `Ok(false)` when the command was refused as uncertain.
pub fn run(args: Args) -> Result<bool> {
    set_threads(args.threads)?;
    if let Some(dir) = &args.out {
        check_out_dir(dir)?;
    }
    let robot = Robot::ur5()?;
    let (scene, sentence, replay) = pick(&args, &robot)?;
    let checkpoint = resolve_checkpoint(args.checkpoint.as_deref())?;
    let policy = load_policy(&checkpoint, args.device)?;
    let camera: CameraConfig = policy.camera().clone();
    let opts = CommandOptions {
        mc_samples: args.mc_samples,
        refuse_uncertain: args.refuse_uncertain,
    };
    let out = run_command_with(&policy, &robot, &scene, &camera, &sentence, &opts)
        .context("cannot run the command")?;
    feedback(&out);
    if args.json {
        let mut v = serde_json::to_value(&out)?;
        if let (Some(r), Some(map)) = (&replay, v.as_object_mut()) {
            map.insert(
                "replay".into(),
                serde_json::json!({
                    "condition": r.condition.name(),
                    "index": r.index,
                    "eval_seed": r.eval_seed,
                    "scene_seed": scene.seed,
                    "sentence": r.sentence,
                }),
            );
        }
        print_line(&serde_json::to_string(&v)?);
    } else {
        print_text(&out, &scene, replay.as_ref());
    }
    if let Some(dir) = &args.out {
        write_pictures(dir, &out, &scene, &camera, &robot, replay.as_ref())?;
    }
    Ok(!out.refused)
}

/// Writes scene.png, trajectory.png and rollout.gif (when executed) into `dir`.
fn write_pictures(
    dir: &std::path::Path,
    out: &CommandOutcome,
    scene: &Scene,
    camera: &CameraConfig,
    robot: &Robot,
    replay: Option<&Replay>,
) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("--out: cannot create {}", dir.display()))?;
    let big = CameraConfig {
        width: 384,
        height: 384,
        ..camera.clone()
    };
    let outcome = out.outcome.as_ref();
    let marks = SceneMarks {
        // A replay's target is its episode's, also when its words fit no single bowl.
        target: out.intended.or(replay.map(|_| scene.target)),
        landing: outcome
            .map(|o| o.landing)
            .filter(|p| p.iter().all(|v| v.is_finite())),
    };
    let status = match (out.refused, out.landed_in, out.success) {
        (true, ..) => "not executed (uncertain)".to_string(),
        (_, Some(i), Some(true)) => format!("landed in bowl {i} (success)"),
        (_, Some(i), Some(false)) => format!("landed in bowl {i} (failure)"),
        (_, Some(i), None) => format!("landed in bowl {i}"),
        (_, None, _) => out
            .failure_detail
            .clone()
            .unwrap_or_else(|| "did not land".into()),
    };
    let spread = out
        .goal_std
        .map(|s| format!("; goal spread {s:.4} rad"))
        .unwrap_or_default();
    let origin = match replay {
        Some(r) => format!(
            "{} #{} at eval seed {} (scene seed {})",
            r.condition, r.index, r.eval_seed, scene.seed
        ),
        None => format!("seed {}", scene.seed),
    };
    let caption = [
        format!("\"{}\"", out.sentence),
        format!("{origin}: {status}{spread}"),
    ];
    let p = dir.join("scene.png");
    scene_figure(&p, scene, &big, &marks, &caption)
        .with_context(|| format!("cannot write {}", p.display()))?;
    let p = dir.join("trajectory.png");
    trajectory_figure(&p, &out.trajectory, out.dt, Some(out.goal), &out.sentence)
        .with_context(|| format!("cannot write {}", p.display()))?;
    if outcome.is_some() {
        let p = dir.join("rollout.gif");
        rollout_gif(
            &p,
            robot,
            scene,
            &big,
            &out.trajectory,
            out.dt,
            &marks,
            &caption,
        )
        .with_context(|| format!("cannot write {}", p.display()))?;
        eprintln!(
            "wrote {}/{{scene.png, trajectory.png, rollout.gif}}",
            dir.display()
        );
    } else {
        eprintln!("wrote {}/{{scene.png, trajectory.png}}", dir.display());
    }
    Ok(())
}

/// The human-readable result.
fn print_text(out: &CommandOutcome, scene: &Scene, replay: Option<&Replay>) {
    if let Some(r) = replay {
        print_line(&format!(
            "evaluation episode {} #{} at eval seed {}: scene seed {}, target bowl {}, command \"{}\"",
            r.condition, r.index, r.eval_seed, scene.seed, scene.target, r.sentence
        ));
    }
    print_line(&format!(
        "scene seed {} ({} bowls):",
        scene.seed,
        scene.bowls.len()
    ));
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
    for r in out
        .named
        .words
        .iter()
        .filter(|r| r.values.len() > 1 && !r.negated)
    {
        eprintln!(
            "note: \"{}\" lies between the bowl colours {}",
            r.word,
            r.values.join(" and ")
        );
    }
    for r in out.named.words.iter().filter(|r| r.negated) {
        eprintln!(
            "warning: \"{}\" is negated; the model was never taught negation and may read it as the target (the fitting bowls below exclude it)",
            r.word
        );
    }
    for w in &out.named.neutral_colours {
        let hues: Vec<&str> = mpn_sim::Color::ALL.iter().map(|c| c.name()).collect();
        eprintln!(
            "note: \"{w}\" is a colour without hue; the bowls come in {}",
            hues.join(", ")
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
