//! `aadc doctor`.

/// Arguments of `aadc doctor`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `aadc doctor`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`aadc doctor` is not implemented yet")
}
