//! `cargo xtask`: the pipelines of mpn.
//!
//! Thin by design: argument parsing and orchestration only; all logic lives in the crates.
//! Each subcommand's arguments and `run` function live in a module of their own.

use clap::{Parser, Subcommand};

mod gen_data;

/// Tensor buffers are allocated and freed every training step; mimalloc keeps the pages
/// mapped instead of returning them to the OS and faulting them back in.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "cargo xtask", about = "mpn pipelines: data, training, evaluation", version)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Generate a dataset: scenes, scripted demonstrations, images and sentences.
    GenData(gen_data::Args),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::GenData(args) => gen_data::run(args),
    }
}
