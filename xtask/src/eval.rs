//! `cargo xtask eval`: evaluate a checkpoint in physics on fresh scenes per condition,
//! with 95 % intervals and the MC-dropout uncertainty test; writes a JSON report and a
//! Markdown report with figures.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use anyhow::{bail, Context, Result};
use mpn_eval::{
    evaluate, failure_gifs, merge_reports, write_report_with, EvalCondition, EvalOptions,
    EvalReport, FailureGifOptions,
};
use mpn_train::MpnPolicy;

use crate::device::DeviceArg;
use crate::util::{
    create_parent, parse_seed, parse_shard, print_line, set_threads, workspace_root, Bar,
};

const AFTER_HELP: &str = "\
Conditions (500 fresh scenes each by default; seeds never meet the training data's):
  color, size, shape  only that feature tells the target apart; the command names only it
  heldout_words       held-out synonyms/templates, minimal naming, 3-5 bowls
  typos               minimal naming with one feature word misspelled (one random edit that
                      is not itself a word), 3-5 bowls
  six_bowls           six bowls (training scenes hold 3-5), minimal naming

Uncertainty: min(episodes, 200) scenes, each with a valid command and one naming an absent
bowl kind, --mc-samples stochastic passes; AUROC of the goal spread for invalid commands.

Checkpoint (when --checkpoint is absent): assets/checkpoints/mpn if it exists, else the newest
runs/*/ holding model.safetensors (its best/ when present).
Outputs: --report DIR (default <checkpoint>/eval, or runs/eval-<name> for assets/ checkpoints)
gets report.md, PNGs and failures/<condition>-<index>.gif, an animation of each of the first
--failure-gifs failed episodes (at most 3 per condition), listed in report.md and in the JSON's
`failure_gifs`; --json FILE (default <report>/eval.json). Schema: docs/evaluation.md.
Every episode replays on its own: `cargo xtask run --condition C --index I --seed S`.

Sharded (a Slurm array, a Kubernetes Indexed Job; docs/performance.md): `--shard I/N` runs
every N-th batch of each condition and of the uncertainty test and writes only that part's
JSON (default <report>/eval-part-I-of-N.json); `--merge PART.json …` rebuilds the report of
the whole evaluation from all N parts — the unsharded run's JSON, timings aside — and writes
it with report.md and the figures (failure animations when the checkpoint loads). Give
every part the same checkpoint path, seed, episodes, conditions, MC passes, --batch-size
and --threads.

Examples:
  cargo xtask eval
  cargo xtask eval --checkpoint runs/quick/best --episodes 100 --mc-samples 10
  cargo xtask eval --conditions color,shape --json /tmp/eval.json
  cargo xtask eval --shard 0/4 --json parts/0.json   # … 3/4 on other machines
  cargo xtask eval --merge parts/*.json --json eval.json --report eval";

/// Arguments of `eval`.
#[derive(clap::Args, Clone, Debug)]
#[command(after_long_help = AFTER_HELP)]
pub struct Args {
    /// Checkpoint directory (config.json + model.safetensors); default: see below.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Scenarios per condition.
    #[arg(long, default_value_t = 500)]
    pub episodes: usize,
    /// Evaluation seed (0…2^64−1; use the training dataset's seed, 0 by default, so that no
    /// evaluation scene can be a training scene).
    #[arg(long, default_value_t = 0, value_parser = parse_seed, allow_negative_numbers = true)]
    pub seed: u64,
    /// Stochastic forward passes per uncertainty command (0 skips the uncertainty test).
    #[arg(long, default_value_t = 30)]
    pub mc_samples: usize,
    /// Uncertainty scenes (default min(episodes, 200)).
    #[arg(long)]
    pub uncertainty_scenes: Option<usize>,
    /// Conditions to run, comma-separated.
    #[arg(long, value_delimiter = ',', value_parser = parse_condition,
          default_value = "color,size,shape,heldout_words,typos,six_bowls")]
    pub conditions: Vec<EvalCondition>,
    /// Write the JSON report here (default <report>/eval.json).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write report.md and the figures into this directory.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Animate at most this many failed episodes into <report>/failures/ (at most 3 per
    /// condition; 0: none).
    #[arg(long, default_value_t = FailureGifOptions::default().total)]
    pub failure_gifs: usize,
    /// Observations per policy call.
    #[arg(long, default_value_t = 64)]
    pub batch_size: usize,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Tensor device of the model: cpu, or cuda (needs a build with `--features cuda`).
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    pub device: DeviceArg,
    /// Evaluate only part I of N (every N-th batch) and write that part's JSON.
    #[arg(long, value_name = "I/N", value_parser = parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// Merge the JSON reports of all N parts of a sharded evaluation (instead of evaluating).
    #[arg(long, value_name = "PART.json", num_args = 1..,
          conflicts_with_all = ["shard", "episodes", "seed", "mc_samples", "uncertainty_scenes",
                                "conditions", "batch_size", "device"])]
    pub merge: Vec<PathBuf>,
}

/// The value parser of condition arguments (`eval --conditions`, `run --condition`).
pub(crate) fn parse_condition(s: &str) -> std::result::Result<EvalCondition, String> {
    s.trim()
        .parse()
        .map_err(|e: mpn_eval::EvalError| e.to_string())
}

fn checked(dir: &Path) -> Result<PathBuf> {
    if !dir.is_dir() {
        bail!(
            "checkpoint {} does not exist (a checkpoint is a directory with config.json and model.safetensors, e.g. runs/quick/best)",
            dir.display()
        );
    }
    if !dir.join("model.safetensors").is_file() {
        bail!(
            "checkpoint {} has no model.safetensors (a checkpoint is a directory with config.json and model.safetensors, e.g. runs/quick/best)",
            dir.display()
        );
    }
    Ok(dir.to_path_buf())
}

fn modified(p: &Path) -> SystemTime {
    std::fs::metadata(p)
        .and_then(|m| m.modified())
        .unwrap_or(SystemTime::UNIX_EPOCH)
}

/// The checkpoint to use: `arg` if given (it must exist), else `assets/checkpoints/mpn` if it
/// holds weights, else the newest `runs/*/` with `model.safetensors` (its `best/` when that
/// holds weights too), else an error saying how to get one.
pub(crate) fn resolve_checkpoint(arg: Option<&Path>) -> Result<PathBuf> {
    if let Some(p) = arg {
        return checked(p);
    }
    let root = workspace_root();
    let shipped = root.join("assets/checkpoints/mpn");
    if shipped.join("model.safetensors").is_file() {
        return Ok(shipped);
    }
    let runs = root.join("runs");
    let mut newest: Option<(SystemTime, PathBuf)> = None;
    if let Ok(entries) = std::fs::read_dir(&runs) {
        for e in entries.flatten() {
            let dir = e.path();
            let weights = dir.join("model.safetensors");
            if !weights.is_file() {
                continue;
            }
            let t = modified(&weights);
            if newest.as_ref().is_none_or(|(best, _)| t > *best) {
                newest = Some((t, dir));
            }
        }
    }
    match newest {
        Some((_, dir)) if dir.join("best/model.safetensors").is_file() => Ok(dir.join("best")),
        Some((_, dir)) => Ok(dir),
        None => bail!(
            "no checkpoint found: pass --checkpoint DIR, or train one (`cargo xtask train --preset quick`, \
             or `cargo xtask pipeline`); looked for {} and {}/*/model.safetensors",
            shipped.display(),
            runs.display()
        ),
    }
}

/// Loads the trained policy in `dir`, with a message naming the directory.
pub(crate) fn load_policy(dir: &Path, device: DeviceArg) -> Result<MpnPolicy> {
    let device = device.open()?;
    MpnPolicy::load_on(dir, &device).with_context(|| {
        format!(
            "cannot load the checkpoint in {} (its config.json must match its model.safetensors)",
            dir.display()
        )
    })
}

/// `report` if given, else `<checkpoint>/eval`, or `runs/eval-<name>` for checkpoints
/// shipped under `assets/`.
fn default_report_dir(checkpoint: &Path) -> PathBuf {
    let root = workspace_root();
    let assets = root.join("assets").canonicalize().ok();
    let ck = checkpoint.canonicalize().ok();
    match (assets, ck) {
        (Some(a), Some(c)) if c.starts_with(&a) => {
            let name = c
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "checkpoint".into());
            root.join("runs").join(format!("eval-{name}"))
        }
        _ => checkpoint.join("eval"),
    }
}

/// Where an evaluation wrote its outputs.
pub(crate) struct Written {
    /// The JSON report.
    pub json: PathBuf,
    /// `report.md`; none for one part of a sharded evaluation (its report comes with
    /// `--merge`).
    pub markdown: Option<PathBuf>,
}

/// Prints the short result table.
pub(crate) fn print_table(r: &EvalReport) {
    print_line(&format!(
        "{:<14} {:>8} {:>8} {:>17}   target error mean/median/p95 (cm)",
        "condition", "episodes", "success", "95 % CI"
    ));
    for (c, cr) in &r.conditions.0 {
        let err = cr
            .target_error_cm
            .as_ref()
            .map(|t| format!("{:.2} / {:.2} / {:.2}", t.mean, t.median, t.p95))
            .unwrap_or_else(|| "–".into());
        print_line(&format!(
            "{:<14} {:>8} {:>7.1}% {:>17}   {err}",
            c.name(),
            cr.episodes,
            100.0 * cr.success_rate,
            format!(
                "[{:.1}, {:.1}] %",
                100.0 * cr.wilson95[0],
                100.0 * cr.wilson95[1]
            ),
        ));
    }
    let u = &r.uncertainty;
    let f = |x: Option<f64>| x.map(|v| format!("{v:.4}")).unwrap_or_else(|| "–".into());
    if u.scenes > 0 {
        print_line(&format!(
            "uncertainty: {} scenes × {} passes: goal spread valid {} rad, invalid {} rad, AUROC {}",
            u.scenes,
            u.mc_samples,
            f(u.valid_goal_std_mean),
            f(u.invalid_goal_std_mean),
            f(u.auroc_invalid)
        ));
    }
    print_line(&format!(
        "wall time {:.1} s ({:.1} episodes/s)",
        r.wall_s, r.timing.episodes_per_s
    ));
}

/// Evaluates the checkpoint `args` name (or the default one) and writes the reports.
pub(crate) fn eval_checkpoint(args: &Args) -> Result<Written> {
    set_threads(args.threads)?;
    let checkpoint = resolve_checkpoint(args.checkpoint.as_deref())?;
    let policy = load_policy(&checkpoint, args.device)?;
    let opts = EvalOptions {
        checkpoint: checkpoint.display().to_string(),
        episodes: args.episodes,
        seed: args.seed,
        mc_samples: args.mc_samples,
        uncertainty_scenes: args.uncertainty_scenes,
        camera: policy.camera().clone(),
        conditions: args.conditions.clone(),
        batch_size: args.batch_size,
        shard: args.shard,
        ..EvalOptions::default()
    };
    let report_dir = args
        .report
        .clone()
        .unwrap_or_else(|| default_report_dir(&checkpoint));
    if let Some((i, n)) = args.shard {
        return eval_part(
            args,
            &policy,
            &opts,
            &report_dir.join(format!("eval-part-{i}-of-{n}.json")),
        );
    }
    // One writer per report directory, for the whole evaluation (fail before the work).
    let _lock = mpn_data::lock::DirLock::acquire(&report_dir)?;
    let json = args
        .json
        .clone()
        .unwrap_or_else(|| report_dir.join("eval.json"));
    eprintln!(
        "evaluating {} on {} × {} episodes (seed {}), uncertainty {} passes",
        checkpoint.display(),
        opts.conditions.len(),
        opts.episodes,
        opts.seed,
        opts.mc_samples
    );
    let bar = Bar::new(args.quiet, "episodes");
    let report = evaluate(&policy, &opts, &bar)
        .with_context(|| format!("evaluating {}", checkpoint.display()))?;
    bar.finish();
    write_outputs(
        &report,
        Some(&policy),
        args.failure_gifs,
        &json,
        &report_dir,
    )
}

/// Evaluates one part of a sharded evaluation and writes its JSON (`--json`, else `default`).
fn eval_part(
    args: &Args,
    policy: &MpnPolicy,
    opts: &EvalOptions,
    default: &Path,
) -> Result<Written> {
    let json = args.json.clone().unwrap_or_else(|| default.to_path_buf());
    let (i, n) = opts.shard.unwrap_or((0, 1));
    eprintln!(
        "evaluating part {i}/{n} of {} on {} × {} episodes (seed {}), uncertainty {} passes",
        opts.checkpoint,
        opts.conditions.len(),
        opts.episodes,
        opts.seed,
        opts.mc_samples
    );
    let bar = Bar::new(args.quiet, "episodes");
    let report = evaluate(policy, opts, &bar)
        .with_context(|| format!("evaluating part {i}/{n} of {}", opts.checkpoint))?;
    bar.finish();
    create_parent(&json, "--json")?;
    let text = serde_json::to_string_pretty(&report)?;
    mpn_data::atomic::write_atomic(&json, text.as_bytes())?;
    print_table(&report);
    print_line(&format!("part {i}/{n}: {}", json.display()));
    print_line("merge all parts with: cargo xtask eval --merge PART.json …");
    Ok(Written {
        json,
        markdown: None,
    })
}

/// Reads the parts' JSON reports and writes the merged report, its Markdown and figures.
fn merge_parts(args: &Args) -> Result<Written> {
    set_threads(args.threads)?;
    let parts = args
        .merge
        .iter()
        .map(|p| {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read the evaluation part {}", p.display()))?;
            serde_json::from_str::<EvalReport>(&text)
                .with_context(|| format!("{} is not the JSON report of an evaluation", p.display()))
        })
        .collect::<Result<Vec<_>>>()?;
    let report = merge_reports(&parts).with_context(|| {
        format!(
            "cannot merge {}",
            args.merge
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    })?;
    let checkpoint = PathBuf::from(&report.checkpoint);
    let report_dir = match &args.report {
        Some(d) => d.clone(),
        None => default_report_dir(&checkpoint),
    };
    let _lock = mpn_data::lock::DirLock::acquire(&report_dir)?;
    let json = args
        .json
        .clone()
        .unwrap_or_else(|| report_dir.join("eval.json"));
    // Failure animations replay episodes with the policy: only when its checkpoint loads.
    let policy = if args.failure_gifs > 0 {
        match load_policy(&checkpoint, args.device) {
            Ok(p) => Some(p),
            Err(e) => {
                eprintln!("warning: no failure animations: {e:#}");
                None
            }
        }
    } else {
        None
    };
    write_outputs(
        &report,
        policy.as_ref(),
        args.failure_gifs,
        &json,
        &report_dir,
    )
}

/// Writes a whole evaluation's JSON (with the failure animations' paths), report.md and
/// figures into `report_dir`, and prints the summary.
fn write_outputs(
    report: &EvalReport,
    policy: Option<&MpnPolicy>,
    failure_gif_count: usize,
    json: &Path,
    report_dir: &Path,
) -> Result<Written> {
    let gif_opts = FailureGifOptions {
        total: failure_gif_count,
        ..FailureGifOptions::default()
    };
    // The animations are extras: the evaluation's results are written without them.
    let gifs = match policy {
        Some(policy) => failure_gifs(policy, report, report_dir, &gif_opts).unwrap_or_else(|e| {
            eprintln!(
                "warning: cannot animate the failed episodes into {}: {e}",
                report_dir.join(mpn_eval::figures::FAILURES_DIR).display()
            );
            Vec::new()
        }),
        None => Vec::new(),
    };
    create_parent(json, "--json")?;
    // The report's JSON plus the animations (paths relative to the report directory).
    let mut value = serde_json::to_value(report)?;
    if let Some(map) = value.as_object_mut() {
        map.insert("failure_gifs".into(), serde_json::to_value(&gifs)?);
    }
    let text = serde_json::to_string_pretty(&value)?;
    mpn_data::atomic::write_atomic(json, text.as_bytes())?;
    let files = write_report_with(report, report_dir, &gifs)
        .with_context(|| format!("cannot write the report into {}", report_dir.display()))?;
    print_table(report);
    print_line(&format!("json:   {}", json.display()));
    print_line(&format!("report: {}", files.markdown.display()));
    if !gifs.is_empty() {
        print_line(&format!(
            "failed episodes animated: {} in {}",
            gifs.len(),
            report_dir.join(mpn_eval::figures::FAILURES_DIR).display()
        ));
    }
    Ok(Written {
        json: json.to_path_buf(),
        markdown: Some(files.markdown),
    })
}

/// Runs `eval`.
pub fn run(args: Args) -> Result<()> {
    if args.merge.is_empty() {
        eval_checkpoint(&args).map(|_| ())
    } else {
        merge_parts(&args).map(|_| ())
    }
}
