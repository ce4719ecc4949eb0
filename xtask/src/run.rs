//! `cargo xtask run` (filled by the evaluation work).

/// Arguments of `run`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `run`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("run is not implemented yet")
}
