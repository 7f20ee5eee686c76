//! `aadc-sitl` refuses what it cannot do before it says `ready` and flies, not after the flight.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn a_truth_file_that_cannot_be_written_is_refused_before_the_flight() {
    let missing = std::env::temp_dir().join(format!("aadc-sitl-cli-{}-none", std::process::id()));
    let truth = missing.join("truth.csv");
    let mut child = Command::new(env!("CARGO_BIN_EXE_aadc-sitl"))
        .args(["--scenario", "sim2", "--speed", "1"])
        .args([
            "--autopilot",
            "udpout:127.0.0.1:9",
            "--gcs",
            "udpin:127.0.0.1:0",
        ])
        .arg("--truth-out")
        .arg(&truth)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // sim2 is 50 s of flight at --speed 1: an exit within 20 s was no flight.
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            panic!("still flying after 20 s with an unwritable --truth-out");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stdout.contains("ready"), "{stdout}");
    assert!(
        stderr.contains("truth file") && stderr.contains(&truth.display().to_string()),
        "{stderr}"
    );
}
