//! `aadc servo`: tools for a person at a real DYNAMIXEL bus.

/// Arguments of `aadc servo`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `aadc servo`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`aadc servo` is not implemented yet")
}
