//! `cargo xtask train` (filled by the trainuation work).

/// Arguments of `train`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `train`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("train is not implemented yet")
}
