//! Reading a flight log back (for `aadc log plot` and `aadc replay`'s trace, which has the
//! same columns and more). Columns are found by their header names, so a log with extra
//! columns (or missing optional ones) still reads. A line that cannot be read (a torn last
//! line after a crash, a damaged line) is skipped with a warning that names the line and its
//! byte offset; everything else is still used.

use std::path::Path;

use anyhow::Context as _;

use super::HEADER;
use crate::core::{CycleRecord, SupervisorState};
use crate::solver::SolveStatus;

/// One cycle of a flight log. Values the log left empty are NaN.
#[derive(Debug, Clone, PartialEq)]
pub struct LogRow {
    pub t_s: f64,
    pub state: SupervisorState,
    /// Attitude quaternion (w, x, y, z), body to NED.
    pub attitude: [f64; 4],
    pub rates_rad_s: [f64; 3],
    pub tau_lum_nm: [f64; 3],
    pub tau_target_nm: [f64; 3],
    pub q_cmd_rad: [f64; 4],
    pub q_meas_rad: [f64; 4],
    pub solve_us: f64,
    pub solver_status: String,
    /// The swing's authority, roll and pitch (NaN in a log written without it).
    pub authority: [f64; 2],
    /// The propellers' torque and total thrust the daemon read from the motor outputs (NaN in
    /// a log written without them).
    pub tau_prop_nm: [f64; 3],
    pub thrust_n: f64,
    /// The values of [`FlightLogData::extra_columns`], in that order.
    pub extra: Vec<f64>,
}

impl LogRow {
    /// A cycle for tests: level, still, the arm at zero, nothing solved, the propellers making
    /// a little torque at a hover's thrust of the default vehicle.
    #[cfg(test)]
    pub fn quiet(t_s: f64, state: SupervisorState) -> LogRow {
        LogRow {
            t_s,
            state,
            attitude: [1.0, 0.0, 0.0, 0.0],
            rates_rad_s: [0.0; 3],
            tau_lum_nm: [0.0; 3],
            tau_target_nm: [0.0; 3],
            q_cmd_rad: [0.0; 4],
            q_meas_rad: [0.0; 4],
            solve_us: 0.0,
            solver_status: String::new(),
            authority: [1.0; 2],
            tau_prop_nm: [0.05, -0.02, 0.01],
            thrust_n: 26.0,
            extra: vec![],
        }
    }

    /// The row a flight log holds for `record` (what reading its line back gives, but for
    /// the six decimals the file keeps), with `extra` columns' values.
    pub fn of_record(record: &CycleRecord, extra: Vec<f64>) -> LogRow {
        let nan4 = [f64::NAN; 4];
        LogRow {
            t_s: record.t_s,
            state: record.state,
            attitude: record.attitude,
            rates_rad_s: record.rates.into(),
            tau_lum_nm: record.tau_lum.into(),
            tau_target_nm: record.tau_target.into(),
            q_cmd_rad: record.q_cmd.unwrap_or(nan4),
            q_meas_rad: record.q_meas.unwrap_or(nan4),
            solve_us: record.solve_us,
            solver_status: record
                .solver_status
                .map_or("", SolveStatus::as_str)
                .to_string(),
            authority: record.authority,
            tau_prop_nm: record.tau_prop.into(),
            thrust_n: record.thrust_n,
            extra,
        }
    }

    /// Roll, pitch, yaw (Euler ZYX, rad) of the attitude; NaN when the log has none.
    pub fn euler_rad(&self) -> [f64; 3] {
        let [w, x, y, z] = self.attitude;
        if !(w.is_finite() && x.is_finite() && y.is_finite() && z.is_finite()) {
            return [f64::NAN; 3];
        }
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let (r, p, yaw) = q.euler_angles();
        [r, p, yaw]
    }
}

/// A flight log as read.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FlightLogData {
    pub rows: Vec<LogRow>,
    /// Columns beyond the flight log's own, in file order.
    pub extra_columns: Vec<String>,
    /// What could not be read, each naming the file, line and byte offset.
    pub warnings: Vec<String>,
}

impl FlightLogData {
    /// The values of an extra column, if the file has it.
    pub fn extra(&self, name: &str) -> Option<usize> {
        self.extra_columns.iter().position(|c| c == name)
    }
}

/// The numeric columns of [`HEADER`], in the order [`LogRow`] keeps them (all but `state`
/// and `solver_status`).
fn numeric_columns() -> impl Iterator<Item = &'static str> {
    HEADER
        .split(',')
        .filter(|c| *c != "state" && *c != "solver_status")
}

/// Opens the flight log at `path` and reads its header; [`Reader::rows`] then streams its
/// cycles, so a log of any length is read in the memory of one line.
pub fn open(path: &Path) -> anyhow::Result<Reader<std::io::BufReader<std::fs::File>>> {
    let file = std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
    Reader::new(
        std::io::BufReader::with_capacity(1 << 16, file),
        &path.display().to_string(),
    )
}

/// Parses a flight log's bytes; `file` names it in errors and warnings.
pub fn parse(bytes: &[u8], file: &str) -> anyhow::Result<FlightLogData> {
    let reader = Reader::new(bytes, file)?;
    let extra_columns = reader.extra_columns().to_vec();
    let mut rows = Vec::new();
    let done = reader.rows(|r| rows.push(r))?;
    Ok(FlightLogData {
        rows,
        extra_columns,
        warnings: done.warnings,
    })
}

/// A flight log whose header is read, its cycles still to come.
///
/// A log saved again by a spreadsheet (a UTF-8 byte order mark first, CRLF line ends) reads
/// as the log itself.
pub struct Reader<R> {
    input: R,
    file: String,
    names: Vec<String>,
    t_col: usize,
    state_col: usize,
    /// Where each of [`numeric_columns`] is, if the file has it.
    numeric: Vec<Option<usize>>,
    status_col: Option<usize>,
    extra_cols: Vec<usize>,
    extra_columns: Vec<String>,
    header_warnings: Vec<String>,
    /// The byte offset of the next line.
    offset: u64,
}

/// What reading every line of a log found besides its cycles.
#[derive(Debug, Clone, PartialEq)]
pub struct Done {
    /// What could not be read, each naming the file, line and byte offset.
    pub warnings: Vec<String>,
    /// How many cycles were read.
    pub rows: u64,
    /// The byte offset just past the last whole line: a second read of a log the daemon is
    /// still writing stops there ([`Reader::until`]) and sees the same lines.
    pub end_offset: u64,
}

impl<R: std::io::BufRead> Reader<R> {
    /// Reads the header of the log `input`; `file` names it in errors and warnings.
    pub fn new(mut input: R, file: &str) -> anyhow::Result<Self> {
        const BOM: &[u8] = b"\xef\xbb\xbf";
        let mut line = Vec::new();
        let n = input
            .read_until(b'\n', &mut line)
            .with_context(|| format!("reading {file}"))?;
        let body = line.strip_prefix(BOM).unwrap_or(&line);
        if body.is_empty() {
            anyhow::bail!("{file}: empty file: not a flight log");
        }
        let header = body
            .strip_suffix(b"\n")
            .and_then(|h| std::str::from_utf8(h).ok())
            .filter(|h| h.starts_with("t_s,"))
            .with_context(|| {
                format!(
                    "{file}: line 1 is not a flight log header (a flight log's first line starts with `t_s,state,`)"
                )
            })?;
        let names: Vec<String> = header
            .trim_end_matches('\r')
            .split(',')
            .map(str::to_string)
            .collect();
        let find = |name: &str| names.iter().position(|n| *n == name);
        let (Some(t_col), Some(state_col)) = (find("t_s"), find("state")) else {
            anyhow::bail!("{file}: line 1: the header has no `t_s` and `state` columns");
        };
        let numeric: Vec<Option<usize>> = numeric_columns().map(find).collect();
        let status_col = find("solver_status");
        let mut header_warnings = Vec::new();
        let missing: Vec<&str> = numeric_columns()
            .zip(&numeric)
            .filter(|(_, i)| i.is_none())
            .map(|(n, _)| n)
            .collect();
        if !missing.is_empty() {
            header_warnings.push(format!(
                "{file}: line 1: no column {}: shown as missing",
                missing.join(", ")
            ));
        }
        let extra_cols: Vec<usize> = (0..names.len())
            .filter(|i| !HEADER.split(',').any(|h| h == names[*i]))
            .collect();
        let extra_columns = extra_cols.iter().map(|&i| names[i].clone()).collect();
        Ok(Self {
            input,
            file: file.to_string(),
            names,
            t_col,
            state_col,
            numeric,
            status_col,
            extra_cols,
            extra_columns,
            header_warnings,
            offset: n as u64,
        })
    }

    /// Columns beyond the flight log's own, in file order.
    pub fn extra_columns(&self) -> &[String] {
        &self.extra_columns
    }

    /// Reads only the lines that end before byte `end` (a [`Done::end_offset`]).
    pub fn until(self, end: u64) -> Reader<std::io::Take<R>> {
        let limit = end.saturating_sub(self.offset);
        Reader {
            input: self.input.take(limit),
            file: self.file,
            names: self.names,
            t_col: self.t_col,
            state_col: self.state_col,
            numeric: self.numeric,
            status_col: self.status_col,
            extra_cols: self.extra_cols,
            extra_columns: self.extra_columns,
            header_warnings: self.header_warnings,
            offset: self.offset,
        }
    }

    /// Gives every readable cycle to `row`, in file order; returns the warnings (the
    /// header's first).
    pub fn rows(mut self, mut row: impl FnMut(LogRow)) -> anyhow::Result<Done> {
        let file = self.file.as_str();
        let mut line_no = 1;
        let mut ignored = Vec::new();
        let mut more_ignored = 0usize;
        let mut ignore = |why: String| {
            if ignored.len() < LISTED_LINES {
                ignored.push(why);
            } else {
                more_ignored += 1;
            }
        };
        // Per column: cells that are `inf` or `nan` written out, and where the first was.
        let mut non_finite: Vec<(u64, Option<(usize, u64)>)> = vec![(0, None); self.names.len()];
        let mut rows = 0u64;
        let mut line = Vec::new();
        let mut end_offset = self.offset;
        loop {
            line.clear();
            let n = self
                .input
                .read_until(b'\n', &mut line)
                .with_context(|| format!("reading {file}"))?;
            if n == 0 {
                break;
            }
            let offset = self.offset;
            self.offset += n as u64;
            line_no += 1;
            let at = || format!("{file}: line {line_no} (byte offset {offset})");
            let Some(body) = line.strip_suffix(b"\n") else {
                ignore(format!(
                    "{}: the last line is incomplete (the log was cut off mid-write): ignored",
                    at()
                ));
                break;
            };
            end_offset = self.offset;
            let Ok(text) = std::str::from_utf8(body) else {
                ignore(format!("{}: not text (invalid UTF-8): ignored", at()));
                continue;
            };
            let text = text.trim_end_matches('\r');
            if text.is_empty() {
                continue;
            }
            match parse_row(
                text,
                &self.names,
                self.t_col,
                self.state_col,
                &self.numeric,
                self.status_col,
                &self.extra_cols,
            ) {
                Ok(r) => {
                    rows += 1;
                    row(r);
                    for (i, f) in text.split(',').enumerate() {
                        if i != self.state_col && Some(i) != self.status_col && spells_non_finite(f)
                        {
                            let e = &mut non_finite[i];
                            e.0 += 1;
                            e.1.get_or_insert((line_no, offset));
                        }
                    }
                }
                Err(why) => ignore(format!("{}: {why}: ignored", at())),
            }
        }
        let mut warnings = self.header_warnings;
        warnings.extend(ignored);
        if more_ignored > 0 {
            warnings.push(format!("{file}: and {more_ignored} more lines ignored"));
        }
        for (i, (n, first)) in non_finite.iter().enumerate() {
            if let Some((line, offset)) = first {
                warnings.push(format!(
                    "{file}: column {}: {n} cells are not finite (inf or nan), the first on line {line} \
                     (byte offset {offset}): shown as gaps, left out of the peaks and percentiles",
                    self.names[i]
                ));
            }
        }
        Ok(Done {
            warnings,
            rows,
            end_offset,
        })
    }
}

/// Most ignored lines listed one by one; the rest are counted in a last warning.
const LISTED_LINES: usize = 20;

/// Whether a cell spells a number that is not finite: Rust reads `inf`, `infinity` and `nan`
/// (any case, signed), and no finite number starts with `i` or `n`.
fn spells_non_finite(cell: &str) -> bool {
    cell.trim_start_matches(['+', '-'])
        .bytes()
        .next()
        .is_some_and(|c| matches!(c.to_ascii_lowercase(), b'i' | b'n'))
}

fn parse_row(
    text: &str,
    names: &[String],
    t_col: usize,
    state_col: usize,
    numeric: &[Option<usize>],
    status_col: Option<usize>,
    extra_cols: &[usize],
) -> Result<LogRow, String> {
    let fields: Vec<&str> = text.split(',').collect();
    if fields.len() != names.len() {
        return Err(format!(
            "{} fields where the header has {}",
            fields.len(),
            names.len()
        ));
    }
    let number = |i: usize| -> Result<f64, String> {
        let f = fields[i];
        if f.is_empty() {
            return Ok(f64::NAN);
        }
        f.parse::<f64>()
            .map_err(|_| format!("`{f}` in column {} is not a number", names[i]))
    };
    let t_s = number(t_col)?;
    if !t_s.is_finite() {
        return Err("no time (t_s)".into());
    }
    let state = SupervisorState::from_name(fields[state_col])
        .ok_or_else(|| format!("unknown state `{}`", fields[state_col]))?;
    let values: Vec<f64> = numeric
        .iter()
        .map(|c| c.map_or(Ok(f64::NAN), number))
        .collect::<Result<_, _>>()?;
    // `values` follows HEADER's numeric columns: t_s, qw..qz, p..r, tau_lum, tau_target,
    // q_cmd, q_meas, solve_us, authority, tau_prop, thrust.
    let take = |from: usize| -> [f64; 4] { std::array::from_fn(|k| values[from + k]) };
    let take3 = |from: usize| -> [f64; 3] { std::array::from_fn(|k| values[from + k]) };
    Ok(LogRow {
        t_s,
        state,
        attitude: take(1),
        rates_rad_s: take3(5),
        tau_lum_nm: take3(8),
        tau_target_nm: take3(11),
        q_cmd_rad: take(14),
        q_meas_rad: take(18),
        solve_us: values[22],
        solver_status: status_col.map_or(String::new(), |c| fields[c].to_string()),
        authority: [values[23], values[24]],
        tau_prop_nm: take3(25),
        thrust_n: values[28],
        extra: extra_cols
            .iter()
            .map(|&c| number(c))
            .collect::<Result<_, _>>()?,
    })
}

#[cfg(test)]
mod tests {
    use super::super::format_record;
    use super::*;
    use crate::core::CycleRecord;
    use nalgebra::Vector3;

    fn log(n: usize) -> String {
        let mut out = format!("{HEADER}\n");
        for k in 0..n {
            format_record(
                &mut out,
                &CycleRecord {
                    t_s: 0.005 * k as f64,
                    state: if k < 3 {
                        SupervisorState::Idle
                    } else {
                        SupervisorState::Active
                    },
                    attitude: [1.0, 0.0, 0.0, 0.0],
                    rates: Vector3::new(0.1, -0.2, 0.3),
                    tau_lum: Vector3::new(0.5, -0.25, 0.0),
                    tau_target: Vector3::new(-0.5, 0.25, 0.0),
                    q_cmd: (k > 0).then_some([0.1, 0.2, 0.3, 0.4]),
                    q_meas: Some([0.0; 4]),
                    solve_us: if k < 3 { 0.0 } else { 40.0 },
                    solver_status: (k >= 3).then_some(crate::solver::SolveStatus::Solved),
                    authority: [1.0, 0.25 * k as f64],
                    tau_prop: nalgebra::Vector3::new(0.05, -0.02, 0.01),
                    thrust_n: 26.0,
                },
            );
        }
        out
    }

    #[test]
    fn what_the_daemon_writes_reads_back() {
        let data = parse(log(5).as_bytes(), "f.csv").unwrap();
        assert!(data.warnings.is_empty(), "{:?}", data.warnings);
        assert_eq!(data.rows.len(), 5);
        let r = &data.rows[4];
        assert_eq!(r.t_s, 0.02);
        assert_eq!(r.state, SupervisorState::Active);
        assert_eq!(r.rates_rad_s, [0.1, -0.2, 0.3]);
        assert_eq!(r.tau_lum_nm, [0.5, -0.25, 0.0]);
        assert_eq!((r.tau_prop_nm, r.thrust_n), ([0.05, -0.02, 0.01], 26.0));
        assert_eq!(r.tau_target_nm, [-0.5, 0.25, 0.0]);
        assert_eq!(r.q_cmd_rad, [0.1, 0.2, 0.3, 0.4]);
        assert_eq!(r.q_meas_rad, [0.0; 4]);
        assert_eq!((r.solve_us, r.solver_status.as_str()), (40.0, "solved"));
        assert_eq!(r.authority, [1.0, 1.0]);
        assert_eq!(data.rows[2].authority, [1.0, 0.5]);
        assert!(data.rows[0].q_cmd_rad.iter().all(|v| v.is_nan()));
        assert_eq!(data.rows[0].euler_rad(), [0.0, 0.0, 0.0]);
    }

    #[test]
    fn a_torn_last_line_is_a_warning_with_its_line_and_offset() {
        let whole = log(4);
        let torn = &whole[..whole.len() - 30];
        let last_start = torn.rfind('\n').unwrap() + 1;
        let data = parse(torn.as_bytes(), "flight.csv").unwrap();
        assert_eq!(data.rows.len(), 3, "the complete lines are still used");
        assert_eq!(data.warnings.len(), 1, "{:?}", data.warnings);
        let w = &data.warnings[0];
        assert!(
            w.starts_with(&format!(
                "flight.csv: line 5 (byte offset {last_start}): the last line is incomplete"
            )),
            "{w}"
        );
    }

    #[test]
    fn a_damaged_line_is_skipped_and_named() {
        let mut text = log(3);
        let second = text.match_indices('\n').nth(1).unwrap().0 + 1;
        text.replace_range(second..second + 8, "garbage!");
        let data = parse(text.as_bytes(), "f.csv").unwrap();
        assert_eq!(data.rows.len(), 2);
        assert!(
            data.warnings[0].starts_with(&format!("f.csv: line 3 (byte offset {second}): ")),
            "{:?}",
            data.warnings
        );
        assert!(data.warnings[0].contains("not a number"));
    }

    /// `log(n)` with the cell of column `col` on data line `k` (from 0) replaced by `value`.
    fn with_cell(n: usize, cells: &[(usize, &str, &str)]) -> String {
        let text = log(n);
        let names: Vec<&str> = HEADER.split(',').collect();
        let mut lines: Vec<Vec<String>> = text
            .lines()
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect();
        for (k, col, value) in cells {
            let i = names.iter().position(|n| n == col).unwrap();
            lines[k + 1][i] = value.to_string();
        }
        lines.iter().map(|l| l.join(",") + "\n").collect()
    }

    #[test]
    fn cells_that_are_not_finite_are_gaps_with_one_warning_per_column() {
        let text = with_cell(
            6,
            &[
                (2, "tau_lum_x_nm", "inf"),
                (3, "tau_lum_x_nm", "-Infinity"),
                (4, "qx", "NaN"),
            ],
        );
        let data = parse(text.as_bytes(), "f.csv").unwrap();
        assert_eq!(data.rows.len(), 6, "every line is still used");
        assert!(data.rows[2].tau_lum_nm[0].is_infinite());
        assert!(data.rows[4].attitude[1].is_nan());
        assert_eq!(data.warnings.len(), 2, "{:?}", data.warnings);
        let third = text.match_indices('\n').nth(2).unwrap().0 + 1;
        assert_eq!(
            data.warnings[1],
            format!(
                "f.csv: column tau_lum_x_nm: 2 cells are not finite (inf or nan), the first on line 4 \
                 (byte offset {third}): shown as gaps, left out of the peaks and percentiles"
            )
        );
        assert!(data.warnings[0].starts_with("f.csv: column qx: 1 cells"));
        // Empty cells are the log's own "unknown": no warning.
        assert!(
            parse(log(6).as_bytes(), "f.csv")
                .unwrap()
                .warnings
                .is_empty()
        );
    }

    #[test]
    fn a_log_whose_every_line_is_refused_lists_twenty_and_counts_the_rest() {
        // A newer version's state name on every line.
        let cells: Vec<(usize, &str, &str)> = (0..50).map(|k| (k, "state", "standby")).collect();
        let data = parse(with_cell(50, &cells).as_bytes(), "new.csv").unwrap();
        assert!(data.rows.is_empty());
        assert_eq!(data.warnings.len(), 21);
        assert!(
            data.warnings[0].contains("unknown state `standby`"),
            "{}",
            data.warnings[0]
        );
        assert_eq!(data.warnings[20], "new.csv: and 30 more lines ignored");
    }

    #[test]
    fn extra_columns_are_kept_and_a_non_log_is_an_error() {
        let mut text = log(2).replacen('\n', ",q1_plan_rad\n", 1);
        text = text
            .lines()
            .enumerate()
            .map(|(i, l)| {
                if i == 0 {
                    format!("{l}\n")
                } else {
                    format!("{l},0.75\n")
                }
            })
            .collect();
        let data = parse(text.as_bytes(), "t.csv").unwrap();
        assert_eq!(data.extra_columns, ["q1_plan_rad"]);
        assert_eq!(data.rows[1].extra, [0.75]);
        assert_eq!(data.extra("q1_plan_rad"), Some(0));
        let e = parse(b"\x89PNG\r\n\x1a\n", "x.png").unwrap_err();
        assert!(e.to_string().starts_with("x.png: line 1 is not"), "{e}");
        assert!(
            parse(b"", "e.csv")
                .unwrap_err()
                .to_string()
                .contains("empty")
        );
    }
}
