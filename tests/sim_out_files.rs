//! A successful `aadc sim --mode compare --out DIR` writes every file the README and
//! interfaces.md list, each complete: `comparison.json`, `{no-swing,aadc}/metrics.json` and
//! `trace.csv`, the PNG figures `report.md` shows, and `report.md`.

use std::path::Path;
use std::process::Command;

const SCENARIO: &str = "name = \"short\"\nduration_s = 2.0\nsettle_s = 1.0\nload_kg = 0.4\n\
[[disturbance]]\naxis = \"pitch\"\nkind = \"step\"\namplitude_nm = 0.3\nstart_s = 0.5\nend_s = 1.5\n";

/// The metrics.json fields interfaces.md lists for every run, and for `aadc` runs.
const METRICS: [&str; 11] = [
    "scenario",
    "mode",
    "duration_s",
    "max_horizontal_offset_m",
    "rms_horizontal_offset_m",
    "max_tilt_deg",
    "rms_tilt_deg",
    "mean_abs_control_torque_nm",
    "mean_motor_speed_rad_s",
    "max_motor_speed_rad_s",
    "rotor_energy_j",
];
const SOLVER_METRICS: [&str; 3] = ["solver_median_us", "solver_p99_us", "solver_max_us"];

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn compare_writes_every_listed_file_complete() {
    let dir = std::env::temp_dir().join(format!("aadc-sim-out-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("short.toml");
    std::fs::write(&scenario, SCENARIO).unwrap();
    let out = dir.join("out");
    let run = Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args(["sim", "--scenario"])
        .arg(&scenario)
        .args(["--mode", "compare", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );

    let comparison = json(&out.join("comparison.json"));
    for mode in ["no-swing", "aadc"] {
        let metrics = json(&out.join(mode).join("metrics.json"));
        assert_eq!(metrics["mode"], mode);
        assert_eq!(metrics["scenario"], "short");
        let wanted = METRICS.iter().chain(if mode == "aadc" {
            SOLVER_METRICS.iter()
        } else {
            [].iter()
        });
        for field in wanted {
            assert!(
                !metrics[field].is_null(),
                "{mode}/metrics.json lacks {field}"
            );
        }
        for field in &METRICS[3..] {
            let ratio = comparison[field].as_f64();
            assert!(
                ratio.is_some_and(f64::is_finite),
                "comparison.json {field}: {ratio:?}"
            );
        }

        // The trace: a header, then whole rows of numbers (empty where there is none, as the
        // objective before the first solve) covering the measured time.
        let trace = std::fs::read_to_string(out.join(mode).join("trace.csv")).unwrap();
        assert!(
            trace.ends_with('\n'),
            "{mode}/trace.csv ends in a half line"
        );
        let mut lines = trace.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(header[0], "t_s");
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        for row in &rows {
            assert_eq!(row.len(), header.len(), "{mode}/trace.csv: {row:?}");
            assert!(
                row.iter().all(|v| v.is_empty() || v.parse::<f64>().is_ok()),
                "{mode}/trace.csv: {row:?}"
            );
        }
        let t = |row: &[&str]| row[0].parse::<f64>().unwrap();
        let (first, last) = (t(&rows[0]), t(&rows[rows.len() - 1]));
        assert!(
            first <= 0.05 && last >= 1.95,
            "{mode}/trace.csv spans {first}..{last} s"
        );
    }

    // The report, and every figure it shows, a whole PNG.
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    let figures: Vec<&str> = report
        .split("](")
        .skip(1)
        .filter_map(|rest| rest.split(')').next())
        .filter(|target| target.ends_with(".png"))
        .collect();
    assert!(figures.len() >= 5, "report.md shows {figures:?}");
    for figure in figures {
        let png = std::fs::read(out.join(figure)).unwrap_or_else(|e| panic!("{figure}: {e}"));
        assert!(
            png.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{figure} is not a PNG"
        );
        assert!(png.ends_with(b"IEND\xaeB`\x82"), "{figure} is cut short");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The command `report.md` says reproduces the run flies it again to the same figures, with
/// the simulated autopilot it played and its parameters.
#[test]
fn the_command_the_report_gives_repeats_the_run() {
    let dir = std::env::temp_dir().join(format!("aadc-sim-again-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("short.toml");
    std::fs::write(&scenario, SCENARIO).unwrap();
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/ardupilot.toml");
    let sim = |args: &[String]| {
        let run = Command::new(env!("CARGO_BIN_EXE_aadc"))
            .args(args)
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
    };
    let first = dir.join("first");
    let args = [
        "sim",
        "--scenario",
        scenario.to_str().unwrap(),
        "--config",
        config.to_str().unwrap(),
        "--autopilot-kind",
        "ardupilot",
        "--param",
        "MOT_SPIN_MIN=0.1",
        "--out",
        first.to_str().unwrap(),
    ];
    sim(&args.map(String::from));
    let report = std::fs::read_to_string(first.join("report.md")).unwrap();
    let command = report
        .split_once("Reproduce with `")
        .and_then(|(_, rest)| rest.split_once('`'))
        .map(|(command, _)| command)
        .unwrap_or_else(|| panic!("no command in {report}"));
    let again = dir.join("again");
    let mut words: Vec<String> = command
        .split_whitespace()
        .skip(1)
        .map(String::from)
        .collect();
    let out = words.iter().position(|w| w == "--out").unwrap() + 1;
    words[out] = again.display().to_string();
    sim(&words);
    assert_eq!(
        json(&again.join("comparison.json")),
        json(&first.join("comparison.json")),
        "`{command}` flew another run"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
