//! `aadc log plot` end to end: a flight log the daemon's own writer produced, with its last
//! line torn as a crash leaves it, becomes figures and a summary; the torn line is a warning
//! naming the file, line and byte offset, and every whole line is still used.

use std::process::Command;

use aadc::core::{CycleRecord, SupervisorState};
use aadc::flightlog::{HEADER, format_record};
use nalgebra::Vector3;

fn flight_log(n: usize) -> String {
    let mut out = format!("{HEADER}\n");
    for k in 0..n {
        let t = 0.01 * k as f64;
        let active = (100..300).contains(&k);
        let d = if active { (t - 1.0).sin() } else { 0.0 };
        format_record(
            &mut out,
            &CycleRecord {
                t_s: t,
                state: if active {
                    SupervisorState::Active
                } else {
                    SupervisorState::Idle
                },
                attitude: [1.0, 0.0, 0.0, 0.0],
                rates: Vector3::new(0.01, -0.02, 0.0),
                tau_lum: Vector3::new(0.0, d, 0.0),
                tau_target: Vector3::new(0.0, -d, 0.0),
                q_cmd: Some([0.0, -1.0 + 0.3 * d, 1.0, 0.0]),
                q_meas: Some([0.0, -1.0 + 0.29 * d, 1.0, 0.0]),
                solve_us: if active { 50.0 + k as f64 } else { 0.0 },
                solver_status: active.then_some(aadc::solver::SolveStatus::Solved),
                authority: [1.0; 2],
                // Hovering throughout; the propellers carry the pitch torque while the swing
                // is off, a tenth of it while it is on.
                tau_prop: Vector3::new(0.0, if active { 0.1 * d } else { 0.4 }, 0.0),
                thrust_n: 35.0,
            },
        );
    }
    out
}

#[test]
fn a_torn_flight_log_is_plotted_and_the_tear_named() {
    let dir = std::env::temp_dir().join(format!("aadc-log-plot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let whole = flight_log(400);
    let torn = &whole[..whole.len() - 40];
    let last_line_at = torn.rfind('\n').unwrap() + 1;
    let log = dir.join("aadc-1.csv");
    std::fs::write(&log, torn).unwrap();
    let out = dir.join("plots");
    let run = Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args(["log", "plot"])
        .arg(&log)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "aadc-1.csv: line 401 (byte offset {last_line_at}): the last line is incomplete"
        )),
        "{stderr}"
    );
    // 399 whole cycles: 3.98 s, 2 s of it active with 200 solves of 150..349 µs.
    assert!(stdout.contains("**Duration** 3.98 s"), "{stdout}");
    assert!(
        stdout.contains("| active | 2.00 | 50.3 % | 1 |"),
        "{stdout}"
    );
    assert!(
        stdout.contains("| 200 | 249.0 | 329.0 | 347.0 | 349.0 |"),
        "{stdout}"
    );
    assert!(stdout.contains("## Could not be read"), "{stdout}");
    // The swing's effect: the propellers' 0.4 N·m with it off; with it on a tenth of |sin|,
    // whose mean over the 2 s is (1 - cos 2) / 2 · 0.1 = 0.071 N·m (RMS 0.077).
    assert!(
        stdout.contains("| time flying | 2.0 s (200 cycles) | 2.0 s (199 cycles) |"),
        "{stdout}"
    );
    assert!(
        stdout.contains("| 0.071 / 0.077 | 0.400 / 0.400 |"),
        "{stdout}"
    );
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert_eq!(summary, stdout);
    for png in [
        "overview.png",
        "attitude.png",
        "rates.png",
        "torques.png",
        "joints.png",
        "solve_time.png",
    ] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
        assert!(
            summary.contains(&format!("]({png})")),
            "{png} not in the summary"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_file_that_is_not_a_flight_log_is_refused_by_name() {
    let dir = std::env::temp_dir().join(format!("aadc-log-plot-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("notes.txt");
    std::fs::write(&bad, "shopping list\neggs\n").unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args(["log", "plot"])
        .arg(&bad)
        .arg("--out")
        .arg(dir.join("o"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(
        stderr.contains("notes.txt: line 1 is not a flight log header"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `text` without the named columns, as a version of the daemon that did not write them.
fn without_columns(text: &str, drop: &[&str]) -> String {
    let names: Vec<&str> = HEADER.split(',').collect();
    let gone: Vec<usize> = drop
        .iter()
        .map(|d| names.iter().position(|n| n == d).unwrap())
        .collect();
    text.lines()
        .map(|l| {
            let kept: Vec<&str> = l
                .split(',')
                .enumerate()
                .filter(|(i, _)| !gone.contains(i))
                .map(|(_, c)| c)
                .collect();
            kept.join(",") + "\n"
        })
        .collect()
}

fn plot(log: &std::path::Path, out: &std::path::Path) -> (bool, String, String) {
    plot_with(log, out, &[])
}

fn plot_with(
    log: &std::path::Path,
    out: &std::path::Path,
    extra: &[&str],
) -> (bool, String, String) {
    let run = Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args(["log", "plot"])
        .arg(log)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    (
        run.status.success(),
        String::from_utf8_lossy(&run.stdout).into_owned(),
        String::from_utf8_lossy(&run.stderr).into_owned(),
    )
}

#[test]
fn an_older_logs_missing_columns_and_a_tools_inf_cells_are_plotted_with_warnings() {
    let dir = std::env::temp_dir().join(format!("aadc-log-plot-old-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // An older daemon (no authority columns); a spreadsheet wrote `inf` into one cell and
    // `nan` into another.
    let mut text = without_columns(&flight_log(400), &["authority_roll", "authority_pitch"]);
    let names: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let tau_y = names.iter().position(|n| *n == "tau_lum_y_nm").unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for (k, value) in [(150, "inf"), (151, "nan")] {
        let mut cells: Vec<&str> = lines[k + 1].split(',').collect();
        cells[tau_y] = value;
        lines[k + 1] = cells.join(",");
    }
    text = lines.join("\n") + "\n";
    let log = dir.join("old.csv");
    std::fs::write(&log, &text).unwrap();
    let (ok, stdout, stderr) = plot(&log, &dir.join("plots"));
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains(
            "old.csv: line 1: no column authority_roll, authority_pitch: shown as missing"
        ),
        "{stderr}"
    );
    assert!(
        stderr.contains("old.csv: column tau_lum_y_nm: 2 cells are not finite (inf or nan), the first on line 152"),
        "{stderr}"
    );
    // The peak is the largest finite value (sin at its top, t ≈ 2.57 s), not the `inf`.
    let peaks = stdout
        .lines()
        .find(|l| l.starts_with("| estimated lumped"))
        .unwrap();
    assert!(
        peaks.contains("1.000 at 2.6 s") && !peaks.contains("inf"),
        "{peaks}"
    );
    assert!(dir.join("plots").join("torques.png").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_empty_log_and_one_with_no_cycles_are_refused_and_write_nothing() {
    let dir = std::env::temp_dir().join(format!("aadc-log-plot-empty-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for (name, text, why) in [
        (
            "empty.csv",
            String::new(),
            "empty.csv: empty file: not a flight log",
        ),
        (
            "header.csv",
            format!("{HEADER}\n"),
            "header.csv: no readable cycles in the flight log",
        ),
    ] {
        let log = dir.join(name);
        std::fs::write(&log, text).unwrap();
        let out = dir.join(format!("out-{name}"));
        let (ok, _, stderr) = plot(&log, &out);
        assert!(!ok);
        assert!(stderr.contains(why), "{stderr}");
        assert!(
            !out.exists(),
            "{name}: a refused log leaves no output directory"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_time_window_plots_only_its_cycles_and_says_so() {
    let dir = std::env::temp_dir().join(format!("aadc-log-plot-window-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("w.csv");
    std::fs::write(&log, flight_log(400)).unwrap();
    // 1.5 to 2.5 s: 101 cycles, all active (the log is active from 1.00 to 2.99 s).
    let (ok, stdout, stderr) = plot_with(&log, &dir.join("w"), &["--from", "1.5", "--to", "2.5"]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("Plotted 101 of the log's 400 cycles: t = 1.50 to 2.50 s (`--from`/`--to`) of the log's 0.00 to 3.99 s."),
        "{stdout}"
    );
    assert!(stdout.contains("**Duration** 1.00 s"), "{stdout}");
    assert!(
        stdout.contains("| active | 1.00 | 100.0 % | 1 |"),
        "{stdout}"
    );
    // A window the log does not reach, and one back to front, are refused by what they are.
    let (ok, _, stderr) = plot_with(&log, &dir.join("none"), &["--from", "10"]);
    assert!(!ok);
    assert!(
        stderr.contains(
            "w.csv: no cycles between 10 and inf s (--from/--to): the log runs from 0.00 to 3.99 s"
        ),
        "{stderr}"
    );
    let (_, _, stderr) = plot_with(&log, &dir.join("back"), &["--from", "3", "--to", "1"]);
    assert!(stderr.contains("--from 3 is after --to 1"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A long, irregular flight: a jittered clock (so the cycle intervals are many distinct
/// values), solve times of six decimals packed closely (with a few slow ones), 60 spells of
/// all four states, refused poses, two solver statuses, an `inf` cell, a damaged line and a
/// torn last line. Its solve percentiles need the second pass (more than 32 distinct values
/// in each's bin of `postflight::ranks`).
fn irregular_flight_log() -> String {
    let mut x = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = format!("{HEADER}\n");
    for k in 0..60_000 {
        let t = 0.01 * k as f64 + 2e-4 * uniform();
        let state = match (k / 1000) % 6 {
            0 | 3 => SupervisorState::Idle,
            1 | 4 => SupervisorState::Active,
            2 => SupervisorState::Failsafe,
            _ => SupervisorState::Fault,
        };
        let active = state == SupervisorState::Active;
        let d = (0.7 * t).sin() + if k == 33_333 { 4.0 } else { 0.0 };
        let solve = if k % 1000 == 500 {
            400.0 + uniform()
        } else {
            40.0 + 1.5 * uniform().powi(2)
        };
        format_record(
            &mut out,
            &CycleRecord {
                t_s: t,
                state,
                attitude: [1.0, 0.0, 0.0, 0.0],
                rates: Vector3::new(0.01 * d, -0.02, 0.0),
                tau_lum: Vector3::new(0.3 * d, d, 0.0),
                tau_target: Vector3::new(0.0, if active { -d } else { 0.0 }, 0.0),
                q_cmd: (state != SupervisorState::Fault && k % 50 != 7).then_some([
                    0.0,
                    -1.0 + 0.3 * d,
                    1.0,
                    0.0,
                ]),
                q_meas: Some([0.0, -1.0 + 0.29 * d, 1.0, 0.0]),
                solve_us: if active { solve } else { 0.0 },
                solver_status: active.then_some(if k % 97 == 0 {
                    aadc::solver::SolveStatus::IterationLimit
                } else {
                    aadc::solver::SolveStatus::Solved
                }),
                authority: [1.0; 2],
                // As a daemon that did not log the propellers wrote it: empty cells.
                tau_prop: Vector3::repeat(f64::NAN),
                thrust_n: f64::NAN,
            },
        );
    }
    let mut lines: Vec<String> = out.lines().map(str::to_string).collect();
    for (line, col, value) in [(20_001, 1, "standby"), (40_001, 9, "inf")] {
        let mut cells: Vec<&str> = lines[line].split(',').collect();
        cells[col] = value;
        lines[line] = cells.join(",");
    }
    let text = lines.join("\n") + "\n";
    text[..text.len() - 25].to_string()
}

/// The streamed summary is the one the whole log in memory gave, with and without a window:
/// `tests/log_plot/irregular*.md` were written by the build of 115a741, which read the whole
/// log and sorted its intervals and solve times; since, only the log's four propeller columns
/// (every line 4 bytes longer, so the warnings' byte offsets) and the summary's section on the
/// swing's effect have been added to them. `AADC_WRITE_FIXTURE=FILE` writes the log to
/// FILE, to write them again with another build.
#[test]
fn a_long_irregular_log_is_summarised_as_the_whole_log_in_memory_was() {
    let dir = std::env::temp_dir().join(format!("aadc-log-plot-irr-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("irregular.csv");
    let text = irregular_flight_log();
    std::fs::write(&log, &text).unwrap();
    if let Ok(keep) = std::env::var("AADC_WRITE_FIXTURE") {
        std::fs::write(keep, &text).unwrap();
    }
    let golden = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/log_plot");
    for (name, window) in [
        ("irregular.md", &[][..]),
        (
            "irregular-window.md",
            &["--from", "95.5", "--to", "412"][..],
        ),
    ] {
        // Run in the log's directory, so that the warnings name it as the golden files do.
        let run = Command::new(env!("CARGO_BIN_EXE_aadc"))
            .current_dir(&dir)
            .args(["log", "plot", "irregular.csv", "--out", name])
            .args(window)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let want = std::fs::read_to_string(golden.join(name)).unwrap();
        assert_eq!(stdout, want, "{name}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
