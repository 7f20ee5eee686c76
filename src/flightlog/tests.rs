use super::*;
use crate::core::SupervisorState;
use nalgebra::Vector3;

fn record(t_s: f64) -> CycleRecord {
    CycleRecord {
        t_s,
        state: SupervisorState::Active,
        attitude: [1.0, 0.0, 0.0, 0.0],
        rates: Vector3::new(0.1, -0.2, 0.3),
        tau_lum: Vector3::new(0.5, -0.25, 0.0),
        tau_target: Vector3::new(-0.5, 0.25, 0.0),
        q_cmd: Some([0.1, 0.2, 0.3, 0.4]),
        q_meas: None,
        solve_us: 17.0,
        solver_status: Some(SolveStatus::Solved),
        authority: [1.0, 0.5],
        tau_prop: nalgebra::Vector3::new(0.05, -0.02, 0.01),
        thrust_n: 26.0,
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aadc-flightlog-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn a_line_has_one_field_per_header_column_and_empty_unknowns() {
    let mut line = String::new();
    format_record(&mut line, &record(1.5));
    assert!(line.ends_with('\n'));
    let fields: Vec<&str> = line.trim_end().split(',').collect();
    assert_eq!(fields.len(), HEADER.split(',').count());
    assert_eq!(fields[0], "1.500000");
    assert_eq!(fields[1], "active");
    assert_eq!(fields[9], "0.500000");
    assert_eq!(fields[15], "0.100000");
    assert_eq!(&fields[19..23], ["", "", "", ""]);
    assert_eq!(fields[23], "17.000000");
    assert_eq!(fields[24], "solved");
    assert_eq!(&fields[25..27], ["1.000000", "0.500000"]);
    assert_eq!(
        &fields[27..],
        ["0.050000", "-0.020000", "0.010000", "26.000000"]
    );
    // Before the first motor report the propellers' columns are empty.
    let mut early = record(0.1);
    early.tau_prop = nalgebra::Vector3::repeat(f64::NAN);
    early.thrust_n = f64::NAN;
    let mut line = String::new();
    format_record(&mut line, &early);
    assert!(line.ends_with(",,,,\n"), "{line}");
}

#[test]
fn lines_reach_the_file_within_a_second_and_all_on_close() {
    let dir = temp_dir("flush");
    let mut log = FlightLog::create(&dir, 42, 0.0).unwrap();
    let path = log.path().to_path_buf();
    assert_eq!(path.file_name().unwrap(), "aadc-42.csv");
    let lines = |p: &Path| std::fs::read_to_string(p).unwrap().lines().count();
    for k in 0..50 {
        assert!(
            log.append(&record(k as f64 * 0.01), k as f64 * 0.01)
                .is_none()
        );
    }
    assert_eq!(
        lines(&path),
        1,
        "only the header before a second has passed"
    );
    assert!(log.append(&record(1.0), 1.0).is_none());
    assert_eq!(lines(&path), 52, "everything up to the one-second mark");
    assert!(log.append(&record(1.01), 1.01).is_none());
    assert!(matches!(log.close(), (None, 0)));
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(text.lines().count(), 53);
    assert!(text.ends_with('\n'), "complete lines only");
    assert!(text.starts_with(HEADER));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn dropping_the_log_keeps_the_buffered_lines() {
    let dir = temp_dir("drop");
    let path = {
        let mut log = FlightLog::create(&dir, 7, 0.0).unwrap();
        assert!(log.append(&record(0.1), 0.1).is_none());
        log.path().to_path_buf()
    };
    assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 2);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_log_saved_again_by_a_spreadsheet_reads_as_the_log() {
    let mut log = format!("{HEADER}\n");
    for k in 0..3 {
        format_record(&mut log, &record(k as f64 * 0.01));
    }
    let plain = read::parse(log.as_bytes(), "a.csv").unwrap();
    let saved = format!("\u{feff}{}", log.replace('\n', "\r\n"));
    let again = read::parse(saved.as_bytes(), "a.csv").unwrap();
    // Compared as printed: the rows hold NaN for the missing measured pose.
    assert_eq!(format!("{:?}", again.rows), format!("{:?}", plain.rows));
    assert!(again.warnings.is_empty(), "{:?}", again.warnings);
    assert_eq!(plain.rows.len(), 3);
}
