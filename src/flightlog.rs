//! The flight log: one CSV line per control cycle, written so that a crash or SIGTERM loses at
//! most the last second. The lines go through a [`RecordFile`]: buffered whole, written at
//! least once a second (the caller passes the time) and on [`FlightLog::close`] or drop, and
//! never torn, not even by a full disk.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::core::CycleRecord;
use crate::logfile::{AppendFile, Outage, RecordFile, Sink as _};
use crate::solver::SolveStatus;

pub mod read;

/// The CSV header; one column per value of [`CycleRecord`].
pub const HEADER: &str = "t_s,state,qw,qx,qy,qz,p_rad_s,q_rad_s,r_rad_s,\
tau_lum_x_nm,tau_lum_y_nm,tau_lum_z_nm,tau_target_x_nm,tau_target_y_nm,tau_target_z_nm,\
q1_cmd_rad,q2_cmd_rad,q3_cmd_rad,q4_cmd_rad,q1_meas_rad,q2_meas_rad,q3_meas_rad,q4_meas_rad,\
solve_us,solver_status,authority_roll,authority_pitch,\
tau_prop_x_nm,tau_prop_y_nm,tau_prop_z_nm,thrust_n";

/// How often buffered lines reach the file, at least.
const FLUSH_INTERVAL_S: f64 = 1.0;

/// Appends one record as a CSV line (with its newline). Unknown values are empty fields.
pub fn format_record(out: &mut String, r: &CycleRecord) {
    let _ = write!(out, "{:.6},{}", r.t_s, r.state.name());
    let numbers = r.attitude.iter().copied();
    let numbers = numbers.chain(r.rates.iter().copied());
    let numbers = numbers.chain(r.tau_lum.iter().copied());
    let numbers = numbers.chain(r.tau_target.iter().copied());
    let numbers = numbers.chain(r.q_cmd.unwrap_or([f64::NAN; 4]));
    let numbers = numbers.chain(r.q_meas.unwrap_or([f64::NAN; 4]));
    numbers
        .chain([r.solve_us])
        .for_each(|v| push_number(out, v));
    let status = r.solver_status.map_or("", SolveStatus::as_str);
    let _ = write!(out, ",{status}");
    r.authority.iter().for_each(|v| push_number(out, *v));
    r.tau_prop
        .iter()
        .chain([&r.thrust_n])
        .for_each(|v| push_number(out, *v));
    out.push('\n');
}

/// Appends `,v` (six decimals), or `,` alone for a value that is not finite: a number column
/// of the flight log, and of files that extend its rows (`aadc replay`'s trace).
pub fn push_number(out: &mut String, v: f64) {
    if v.is_finite() {
        let _ = write!(out, ",{v:.6}");
    } else {
        out.push(',');
    }
}

/// A CSV flight log file.
pub struct FlightLog {
    file: RecordFile<AppendFile>,
    path: PathBuf,
    line: String,
}

impl FlightLog {
    /// Creates `DIR/aadc-<unix seconds>.csv` (DIR is created if missing) and writes the header.
    pub fn create(dir: &Path, unix_s: u64, now_s: f64) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let path = dir.join(format!("aadc-{unix_s}.csv"));
        let mut sink = AppendFile::create(&path)?;
        let header = format!("{HEADER}\n");
        sink.append(header.as_bytes())?;
        Ok(Self {
            file: RecordFile::new(sink, header.len() as u64, FLUSH_INTERVAL_S, now_s),
            path,
            line: String::new(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Buffers one record; writes the buffer out if the last write is a second old. Says when
    /// the disk fills up and when writing works again (see [`RecordFile`]).
    pub fn append(&mut self, record: &CycleRecord, now_s: f64) -> Option<Outage> {
        self.line.clear();
        format_record(&mut self.line, record);
        let line = self.line.as_bytes();
        self.file
            .append(now_s, |buffer| buffer.extend_from_slice(line))
    }

    /// Writes the buffered lines to the file.
    pub fn flush(&mut self, now_s: f64) -> Option<Outage> {
        self.file.flush(now_s)
    }

    /// Writes everything and syncs the file to disk; see [`RecordFile::close`].
    pub fn close(self) -> (Option<Outage>, u64) {
        self.file.close()
    }
}

#[cfg(test)]
mod tests;
