//! `cargo xtask gen-data` (filled by the dataset work).

/// Arguments of `gen-data`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `gen-data`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("gen-data is not implemented yet")
}
