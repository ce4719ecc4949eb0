//! `cargo xtask pipeline`: gen-data → train → eval → report, by calling the other
//! subcommands with the arguments a user would type.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Parser;

use crate::eval::eval_checkpoint;
use crate::util::workspace_root;
use crate::{eval, gen_data, train};

const AFTER_HELP: &str = "\
Steps (each resumable: rerunning skips complete dataset shards; training continues with
--resume when the run directory already holds a checkpoint). D = --data (default data/P),
R = --out (default runs/P):
  1. gen-data --preset P --out D                 (seed 0)
  2. train    --preset P --data D --out R
  3. eval     --checkpoint R/best (or R) --episodes E --mc-samples K
              --report R/eval --json R/eval/eval.json
Evaluation size per preset: tiny 20 episodes × 5 passes, quick 200 × 20, paper 500 × 30.

Examples:
  cargo xtask pipeline --preset tiny
  cargo xtask pipeline --preset quick --episodes 500";

/// Arguments of `pipeline`.
#[derive(clap::Args, Clone, Debug)]
#[command(after_long_help = AFTER_HELP)]
pub struct Args {
    /// Dataset, training and evaluation preset.
    #[arg(long, default_value = "quick", value_parser = ["tiny", "quick", "paper", "paper-original"])]
    pub preset: String,
    /// Evaluation episodes per condition (default: the preset's).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Stochastic passes of the uncertainty test (default: the preset's).
    #[arg(long)]
    pub mc_samples: Option<usize>,
    /// Override train.epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Dataset directory (default data/<preset>).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Run directory (default runs/<preset>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// Evaluation episodes and MC passes of a preset.
fn eval_size(preset: &str) -> (usize, usize) {
    match preset {
        "tiny" => (20, 5),
        "paper" | "paper-original" => (500, 30),
        _ => (200, 20),
    }
}

/// Parses `argv` (without the program name) as the arguments of a subcommand, exactly as
/// the command line would.
fn parse<A: clap::Args>(name: &str, argv: &[String]) -> Result<A> {
    #[derive(Parser)]
    struct Wrap<A: clap::Args> {
        #[command(flatten)]
        args: A,
    }
    let all = std::iter::once(name.to_string()).chain(argv.iter().cloned());
    Ok(Wrap::<A>::try_parse_from(all)
        .with_context(|| format!("pipeline: building `{name} {}`", argv.join(" ")))?
        .args)
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Runs `pipeline`.
pub fn run(args: Args) -> Result<()> {
    let root = workspace_root();
    let p = args.preset.as_str();
    let data = args
        .data
        .clone()
        .unwrap_or_else(|| root.join("data").join(train::data_preset(p)));
    let run_dir = args
        .out
        .clone()
        .unwrap_or_else(|| root.join("runs").join(p));
    let quiet: Vec<String> = if args.quiet {
        vec!["--quiet".into()]
    } else {
        Vec::new()
    };
    let threads: Vec<String> = match args.threads {
        Some(n) => vec!["--threads".into(), n.to_string()],
        None => Vec::new(),
    };

    // 1. Data.
    let mut argv: Vec<String> = vec![
        "--preset".into(),
        train::data_preset(p).into(),
        "--out".into(),
        s(&data),
    ];
    argv.extend(quiet.iter().cloned());
    eprintln!("== pipeline 1/3: gen-data {}", argv.join(" "));
    gen_data::run(parse::<gen_data::Args>("gen-data", &argv)?).context("pipeline: gen-data")?;

    // 2. Training (resumes a run directory that already holds a checkpoint).
    let mut argv: Vec<String> = vec![
        "--preset".into(),
        p.into(),
        "--data".into(),
        s(&data),
        "--out".into(),
        s(&run_dir),
    ];
    if run_dir.join("state.json").is_file() {
        argv.push("--resume".into());
    }
    if let Some(e) = args.epochs {
        argv.extend(["--epochs".into(), e.to_string()]);
    }
    argv.extend(threads.iter().cloned());
    argv.extend(quiet.iter().cloned());
    eprintln!("== pipeline 2/3: train {}", argv.join(" "));
    let trained =
        train::run_train(parse::<train::Args>("train", &argv)?).context("pipeline: train")?;

    // 3. Evaluation and report.
    let checkpoint: PathBuf = if trained.join("best/model.safetensors").is_file() {
        trained.join("best")
    } else {
        trained.clone()
    };
    let (episodes, mc) = eval_size(p);
    let report = trained.join("eval");
    let mut argv: Vec<String> = vec![
        "--checkpoint".into(),
        s(&checkpoint),
        "--episodes".into(),
        args.episodes.unwrap_or(episodes).to_string(),
        "--mc-samples".into(),
        args.mc_samples.unwrap_or(mc).to_string(),
        "--report".into(),
        s(&report),
        "--json".into(),
        s(&report.join("eval.json")),
    ];
    argv.extend(threads.iter().cloned());
    argv.extend(quiet.iter().cloned());
    eprintln!("== pipeline 3/3: eval {}", argv.join(" "));
    let written =
        eval_checkpoint(&parse::<eval::Args>("eval", &argv)?).context("pipeline: eval")?;
    let json = written.json.display();
    crate::util::print_line(&match &written.markdown {
        Some(md) => format!("pipeline done: report {} (JSON {json})", md.display()),
        None => format!("pipeline done: JSON {json}"),
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The command lines the pipeline builds must parse with each subcommand's own
    /// arguments (catches drift when a subcommand renames a flag).
    #[test]
    fn step_arguments_parse() {
        let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        parse::<gen_data::Args>(
            "gen-data",
            &v(&["--preset", "tiny", "--out", "d", "--quiet"]),
        )
        .unwrap();
        let t = parse::<train::Args>(
            "train",
            &v(&[
                "--preset",
                "tiny",
                "--data",
                "d",
                "--out",
                "r",
                "--resume",
                "--epochs",
                "2",
                "--threads",
                "1",
                "--quiet",
            ]),
        )
        .unwrap();
        assert_eq!(t.data.as_deref(), Some(Path::new("d")));
        let e = parse::<eval::Args>(
            "eval",
            &v(&[
                "--checkpoint",
                "r/best",
                "--episodes",
                "20",
                "--mc-samples",
                "5",
                "--report",
                "r/eval",
                "--json",
                "r/eval/eval.json",
                "--threads",
                "1",
                "--quiet",
            ]),
        )
        .unwrap();
        assert_eq!(
            (e.episodes, e.mc_samples, e.conditions.len()),
            (20, 5, mpn_eval::EvalCondition::ALL.len())
        );
        assert!(parse::<eval::Args>("eval", &v(&["--conditions", "colour"])).is_err());
    }
}
