//! The `aadc` binary: the command line of [`aadc::cli::Cli`], one subcommand per job.

use clap::Parser;

fn main() -> std::process::ExitCode {
    match aadc::cli::run(aadc::cli::Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aadc: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
