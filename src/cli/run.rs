//! `aadc run`.

/// Arguments of `aadc run`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `aadc run`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`aadc run` is not implemented yet")
}
