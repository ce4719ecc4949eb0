//! `cargo xtask`: the pipelines of mpn.
//!
//! Thin by design: argument parsing and orchestration only; all logic lives in the crates.
//! Each subcommand's arguments and `run` function live in a module of their own.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod bench;
mod calibrate;
mod device;
mod eval;
mod gen_data;
mod pipeline;
mod run;
mod scene;
mod train;
mod util;

/// Tensor buffers are allocated and freed every training step; mimalloc keeps the pages
/// mapped instead of returning them to the OS and faulting them back in.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "cargo xtask",
    about = "mpn pipelines: data, training, evaluation",
    version
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Generate a dataset: scenes, scripted demonstrations, images and sentences.
    GenData(gen_data::Args),
    /// Train an MPN (generates the preset's dataset first if `--data` is absent).
    Train(train::Args),
    /// Evaluate a checkpoint in physics on fresh scenes, per condition, with intervals.
    Eval(eval::Args),
    /// Measure a checkpoint's goal-spread threshold for calling a command uncertain.
    Calibrate(calibrate::Args),
    /// Print the scene a seed makes.
    Scene(scene::Args),
    /// Execute one typed command in a seeded scene.
    Run(run::Args),
    /// gen-data → train → eval → report in one command.
    Pipeline(pipeline::Args),
    /// Benchmark every stage (DMP, data generation, rendering, training step, evaluation).
    Bench(bench::Args),
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => match interrupted(&e) {
            Some(line) => {
                eprintln!("{line}");
                ExitCode::from(util::EXIT_INTERRUPTED)
            }
            None => {
                eprintln!("Error: {e:?}");
                ExitCode::FAILURE
            }
        },
    }
}

/// The one line to print when `e` is a job stopped by SIGTERM/SIGINT at a safe point.
fn interrupted(e: &anyhow::Error) -> Option<String> {
    for cause in e.chain() {
        if let Some(mpn_train::TrainError::Interrupted { epoch, step, .. }) = cause.downcast_ref() {
            let mut argv: Vec<String> = std::env::args().skip(1).collect();
            let how = if argv.first().is_some_and(|a| a == "train") {
                if !argv.iter().any(|a| a == "--resume") {
                    argv.push("--resume".into());
                }
                format!("`cargo xtask {}`", argv.join(" "))
            } else {
                format!("`cargo xtask {}` (it resumes the run)", argv.join(" "))
            };
            return Some(format!(
                "interrupted at epoch {epoch} step {step}; continue with {how}"
            ));
        }
        let message = match cause.downcast_ref() {
            Some(mpn_data::DataError::Interrupted { message }) => Some(message),
            _ => match cause.downcast_ref() {
                Some(mpn_eval::EvalError::Interrupted { message }) => Some(message),
                _ => None,
            },
        };
        if let Some(m) = message {
            return Some(format!("interrupted: {m}"));
        }
    }
    None
}

fn run() -> anyhow::Result<()> {
    // candle 0.11 re-reads /proc/cpuinfo on every matmul unless RAYON_NUM_THREADS is set
    // (~24 µs per call): pin it to the machine's parallelism before any tensor work.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        std::env::set_var("RAYON_NUM_THREADS", n.to_string());
    }
    match Cli::parse().cmd {
        Cmd::GenData(args) => gen_data::run(args),
        Cmd::Train(args) => train::run(args),
        Cmd::Eval(args) => eval::run(args),
        Cmd::Calibrate(args) => calibrate::run(args),
        Cmd::Scene(args) => scene::run(args),
        Cmd::Run(args) => {
            if !run::run(args)? {
                std::process::exit(run::EXIT_REFUSED.into());
            }
            Ok(())
        }
        Cmd::Pipeline(args) => pipeline::run(args),
        Cmd::Bench(args) => bench::run(args),
    }
}
