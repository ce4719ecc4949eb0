//! `cargo xtask scene` (filled by the evaluation work).

/// Arguments of `scene`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `scene`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("scene is not implemented yet")
}
