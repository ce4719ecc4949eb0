//! `cargo xtask`: the pipelines of mpn.
//!
//! Thin by design: argument parsing and orchestration only; all logic lives in the crates.
//! Each subcommand's arguments and `run` function live in a module of their own.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod alloc;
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
    alloc::keep_freed_pages();
    util::matmuls_on_one_thread();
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

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::Cli;

    /// The words of a shell command line: whitespace-separated, double quotes grouping,
    /// a `#` outside quotes starting a comment.
    fn shell_words(line: &str) -> Vec<String> {
        let (mut words, mut word, mut quoted, mut any) = (Vec::new(), String::new(), false, false);
        for c in line.chars() {
            match c {
                '"' => (quoted, any) = (!quoted, true),
                '#' if !quoted => break,
                c if c.is_whitespace() && !quoted => {
                    if any {
                        words.push(std::mem::take(&mut word));
                    }
                    any = false;
                }
                c => {
                    word.push(c);
                    any = true;
                }
            }
        }
        if any {
            words.push(word);
        }
        words
    }

    /// Every `cargo xtask …` example in the README, the docs and the subcommands' help
    /// parses with today's flags (`--help` lines only need to name real subcommands).
    #[test]
    fn documented_commands_parse() {
        let docs = [
            ("README.md", include_str!("../../README.md")),
            (
                "docs/evaluation.md",
                include_str!("../../docs/evaluation.md"),
            ),
        ];
        let mut n = 0;
        for (file, text) in docs {
            for line in text.lines() {
                let Some(at) = line.find("cargo xtask ") else {
                    continue;
                };
                let words = shell_words(&line[at + "cargo xtask ".len()..]);
                // Prose mentions (`cargo xtask train`) end in a backtick, synopses hold
                // `[--flag VALUE]`: neither is a command to type.
                let synopsis = words.iter().any(|w| w.starts_with('['));
                if words.is_empty() || line[at..].contains('`') || synopsis {
                    continue;
                }
                let argv = std::iter::once("cargo xtask".to_string()).chain(words);
                match Cli::try_parse_from(argv) {
                    Ok(_) => n += 1,
                    Err(e) if e.kind() == clap::error::ErrorKind::DisplayHelp => n += 1,
                    Err(e) => panic!("{file}: `{line}` does not parse: {e}"),
                }
            }
        }
        assert!(n >= 8, "only {n} documented commands found");
    }

    #[test]
    fn shell_words_group_quotes() {
        assert_eq!(
            shell_words(r#"run --seed 7 --sentence "put it in" --out o/  # note"#),
            [
                "run",
                "--seed",
                "7",
                "--sentence",
                "put it in",
                "--out",
                "o/"
            ]
        );
    }
}
