//! `aadc model`.

/// Arguments of `aadc model`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `aadc model`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`aadc model` is not implemented yet")
}
