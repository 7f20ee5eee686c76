//! `aadc solve`.

/// Arguments of `aadc solve`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `aadc solve`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`aadc solve` is not implemented yet")
}
