//! `aadc config`: print the configuration (the default, or FILE checked) as commented TOML.

use anyhow::Context as _;
use std::path::PathBuf;

/// Arguments of `aadc config`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file to check and print (default: the built-in configuration).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the daemon's MAVLink parameters instead, one a line in list order
    /// (`param_index`): name, minimum, maximum, and `integer` for whole-number ones.
    #[arg(long, conflicts_with = "config")]
    pub params: bool,
}

/// Runs `aadc config`: the checks `aadc run` makes of the file before it opens anything
/// (every value, the signing key file, the daemon's settings), then the print.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.params {
        print!("{}", params_table());
        return Ok(());
    }
    let config = crate::config::Config::load_or_default(args.config.as_deref())?;
    let origin = args
        .config
        .as_deref()
        .map_or("(built-in)".into(), |p| p.display().to_string());
    config
        .signing_key()
        .with_context(|| format!("configuration file {origin}"))?;
    crate::core::CoreSettings::from_config(&config)
        .with_context(|| format!("configuration file {origin}"))?;
    print!("{}", crate::config::to_commented_toml(&config));
    Ok(())
}

/// The parameter table of [`crate::core::params::PARAMS`] as `aadc config --params` prints it.
fn params_table() -> String {
    use crate::numfmt::compact;
    crate::core::params::PARAMS
        .iter()
        .map(|p| {
            let kind = if p.integer { " integer" } else { "" };
            format!("{} {} {}{kind}\n", p.name, compact(p.min), compact(p.max))
        })
        .collect()
}
