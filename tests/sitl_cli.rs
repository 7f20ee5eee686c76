//! `aadc-sitl` refuses what it cannot do before it says `ready` and flies, not after the flight.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Runs `aadc-sitl --scenario sim2 ARGS` (links to nobody) and returns its standard error,
/// after checking it failed before it said `ready`: sim2 is 50 s of flight at `--speed 1`,
/// so an exit within 20 s was no flight.
fn refused(args: &[&str], what: &str) -> String {
    let mut child = Command::new(env!("CARGO_BIN_EXE_aadc-sitl"))
        .args(["--scenario", "sim2"])
        .args(args)
        .args([
            "--autopilot",
            "udpout:127.0.0.1:9",
            "--gcs",
            "udpin:127.0.0.1:0",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            panic!("still flying after 20 s with {what}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{what}: {stderr}");
    assert!(!stdout.contains("ready"), "{stdout}");
    stderr
}

#[test]
fn a_truth_file_that_cannot_be_written_is_refused_before_the_flight() {
    let missing = std::env::temp_dir().join(format!("aadc-sitl-cli-{}-none", std::process::id()));
    let truth = missing.join("truth.csv");
    let truth_arg = truth.display().to_string();
    let stderr = refused(
        &["--speed", "1", "--truth-out", &truth_arg],
        "an unwritable --truth-out",
    );
    assert!(
        stderr.contains("truth file") && stderr.contains(&truth_arg),
        "{stderr}"
    );
}

#[test]
fn a_speed_out_of_range_is_refused_with_the_range() {
    // Accepted, 1e-300 would be a flight that never advances.
    for speed in ["1e-300", "0", "-1", "NaN", "inf", "1e9"] {
        let flag = format!("--speed={speed}");
        let stderr = refused(&[&flag], &flag);
        assert!(
            stderr.contains("expected a real-time factor in 0.01..=100"),
            "{flag}: {stderr}"
        );
    }
}

#[test]
fn an_output_parameter_out_of_its_range_is_refused_with_the_range() {
    let stderr = refused(&["--param", "THR_MDL_FAC=1e300"], "THR_MDL_FAC=1e300");
    assert!(
        stderr.contains("THR_MDL_FAC = 1e300: expected 0..=1"),
        "{stderr}"
    );
}

#[test]
fn a_pulse_range_with_its_maximum_not_above_its_minimum_is_refused() {
    let stderr = refused(
        &[
            "--autopilot-kind",
            "ardupilot",
            "--param",
            "MOT_PWM_MIN=1500",
            "--param",
            "MOT_PWM_MAX=1450",
        ],
        "MOT_PWM_MAX below MOT_PWM_MIN",
    );
    assert!(
        stderr
            .contains("MOT_PWM_MAX = 1450.0: expected at least 100 µs above MOT_PWM_MIN = 1500.0"),
        "{stderr}"
    );
}
