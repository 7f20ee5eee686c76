//! `aadc config`.

/// Arguments of `aadc config`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `aadc config`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`aadc config` is not implemented yet")
}
