//! `aadc config`: print the configuration (the default, or FILE checked) as commented TOML.

use std::path::PathBuf;

/// Arguments of `aadc config`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file to check and print (default: the built-in configuration).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Runs `aadc config`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = crate::config::Config::load_or_default(args.config.as_deref())?;
    print!("{}", crate::config::to_commented_toml(&config));
    Ok(())
}
