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
