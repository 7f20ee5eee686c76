//! The command line of `dxl-mockbus` (`src/bin/dxl-mockbus.rs`), here so that the README's
//! examples can be checked against the same parser the binary runs.

use std::path::PathBuf;

#[derive(Debug, clap::Parser)]
#[command(
    name = "dxl-mockbus",
    version,
    about = "Simulated DYNAMIXEL XM430-W350 servos on a pseudo-terminal"
)]
pub struct Args {
    /// Path of the link to the pty that clients open (replaced if it exists).
    #[arg(long, value_name = "PATH")]
    pub link: PathBuf,
    /// Servo IDs on the bus.
    #[arg(long, value_delimiter = ',', default_value = "11,12,13,14,15")]
    pub ids: Vec<u8>,
    /// Bus baud rate (the servos' Baud Rate register is set to match).
    #[arg(long, default_value_t = 1_000_000)]
    pub baud: u32,
    /// Record the session (both directions, timed) to FILE in the `dxl-bus-recording v1` format.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Play the timed fault script FILE (TOML `[[fault]]` tables: at_s, optional until_s
    /// and ids, kind = silent | drop | corrupt | delay | no_fast_read | strict_reads | model |
    /// overload | overheating | electrical_shock | encoder | input_voltage | reboot); times count from
    /// the `ready` line. Each fault is announced on stderr as it happens.
    #[arg(long, value_name = "FILE")]
    pub faults: Option<PathBuf>,
    /// Also read faults from standard input, one a line as a TOML inline table, their times
    /// counting from when the line is read: `{ at_s = 0, until_s = 1, ids = [13], kind = "silent" }`.
    #[arg(long)]
    pub faults_stdin: bool,
}
