//! `cargo xtask pipeline` (filled by the evaluation work).

/// Arguments of `pipeline`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `pipeline`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("pipeline is not implemented yet")
}
