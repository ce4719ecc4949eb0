//! `cargo xtask`: the pipelines of mpn (data generation, training, evaluation, …).
//!
//! Thin by design: argument parsing and orchestration only; all logic lives in the crates.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "cargo xtask", about = "mpn pipelines", version)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Print the workspace layout and which pipelines exist.
    Info,
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Info => {
            println!("mpn workspace: crates mpn-lang, mpn-vision, mpn-dmp, mpn-sim, mpn-train");
            Ok(())
        }
    }
}
