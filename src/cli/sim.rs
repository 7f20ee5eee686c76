//! `aadc sim`.

/// Arguments of `aadc sim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `aadc sim`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`aadc sim` is not implemented yet")
}
