//! `aadc sim` refuses a bad scenario file before flying anything, naming the field at fault,
//! and a simulated autopilot that never sends the stream the configuration reads.

use std::path::PathBuf;
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aadc-sim-scenario-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `aadc sim` on a scenario file with `text`; returns (success, stderr).
fn sim_with(name: &str, text: &str) -> (bool, String, PathBuf) {
    let dir = scratch(name);
    let file = dir.join("scenario.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    let result = Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args(["sim", "--scenario"])
        .arg(&file)
        .args(["--mode", "compare", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    (
        result.status.success(),
        String::from_utf8_lossy(&result.stderr).into_owned(),
        out,
    )
}

const GOOD_HEAD: &str = "name = \"gusty\"\nduration_s = 5.0\nload_kg = 0.4\n";

#[test]
fn a_sine_without_period_names_the_field() {
    let text = format!(
        "{GOOD_HEAD}[[disturbance]]\naxis = \"pitch\"\nkind = \"sine\"\namplitude_nm = 1.0\nstart_s = 1.0\nend_s = 2.0\n"
    );
    let (ok, stderr, out) = sim_with("period", &text);
    assert!(!ok);
    assert!(stderr.contains("disturbance[0].period_s"), "{stderr}");
    assert!(!out.exists(), "nothing is written for a refused scenario");
}

#[test]
fn a_negative_duration_names_the_field() {
    let (ok, stderr, _) = sim_with(
        "duration",
        "name = \"x\"\nduration_s = -1.0\nload_kg = 0.0\n",
    );
    assert!(!ok);
    assert!(stderr.contains("duration_s"), "{stderr}");
}

#[test]
fn an_unknown_field_and_an_unknown_axis_are_named() {
    let (ok, stderr, _) = sim_with("unknown", &format!("{GOOD_HEAD}wind = 3.0\n"));
    assert!(!ok);
    assert!(stderr.contains("wind"), "{stderr}");
    let text = format!(
        "{GOOD_HEAD}[[disturbance]]\naxis = \"heave\"\nkind = \"step\"\namplitude_nm = 1.0\nstart_s = 1.0\nend_s = 2.0\n"
    );
    let (ok, stderr, _) = sim_with("axis", &text);
    assert!(!ok);
    assert!(
        stderr.contains("heave") && stderr.contains("axis"),
        "{stderr}"
    );
}

#[test]
fn an_unknown_builtin_is_named() {
    let out = Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args(["sim", "--scenario", "sim9", "--mode", "aadc", "--out"])
        .arg(scratch("builtin").join("out"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("sim9") && stderr.contains("sim1, sim2"),
        "{stderr}"
    );
}

#[test]
fn absurd_sizes_are_refused_before_flying() {
    // A day-long flight would fill the memory with its trace before it said anything.
    let (ok, stderr, out) = sim_with("long", "name = \"x\"\nduration_s = 1e9\nload_kg = 0.0\n");
    assert!(!ok);
    assert!(
        stderr.contains("settle_s + duration_s") && stderr.contains("at most 3600 s"),
        "{stderr}"
    );
    assert!(!out.exists(), "nothing is written for a refused scenario");
    let (ok, stderr, _) = sim_with(
        "settle",
        "name = \"x\"\nduration_s = 1.0\nsettle_s = 1e9\nload_kg = 0.0\n",
    );
    assert!(!ok);
    assert!(stderr.contains("at most 3600 s"), "{stderr}");
    // A million terms would be summed on every 1 ms step.
    let term = "[[disturbance]]\naxis = \"roll\"\nkind = \"step\"\namplitude_nm = 0.0\nstart_s = 0.0\nend_s = 1.0\n";
    let (ok, stderr, out) = sim_with("terms", &format!("{GOOD_HEAD}{}", term.repeat(1001)));
    assert!(!ok);
    assert!(
        stderr.contains("`disturbance`") && stderr.contains("1001 terms"),
        "{stderr}"
    );
    assert!(!out.exists());
}

#[test]
fn a_directory_given_as_the_scenario_or_the_configuration_is_named_once() {
    let dir = scratch("a-directory");
    for flag in ["--scenario", "--config"] {
        let mut args = vec!["sim", "--scenario", "sim1", "--mode", "aadc"];
        let d = dir.display().to_string();
        if flag == "--scenario" {
            args[2] = &d;
        } else {
            args.extend(["--config", &d]);
        }
        let out = Command::new(env!("CARGO_BIN_EXE_aadc"))
            .args(&args)
            .arg("--out")
            .arg(dir.join("out"))
            .output()
            .unwrap();
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            stderr.matches("Is a directory").count(),
            1,
            "{flag}: the cause once: {stderr}"
        );
        assert!(stderr.contains(&d), "{stderr}");
    }
}

#[test]
fn a_name_that_is_no_file_name_is_refused() {
    // The name becomes `worst/01-NAME.toml` and `cases/NAME/` under a sweep's --out. The
    // names as TOML values: a literal backslash, and a tab.
    for name in [
        "'../../escaped'",
        "'/etc/x'",
        "'a\\b'",
        "'..'",
        "\"tab\\tthere\"",
    ] {
        let (ok, stderr, out) = sim_with(
            "name",
            &format!("name = {name}\nduration_s = 1.0\nload_kg = 0.0\n"),
        );
        assert!(!ok, "{name}");
        assert!(
            stderr.contains("`name`") && stderr.contains("not a file name"),
            "{name}: {stderr}"
        );
        assert!(!out.exists());
    }
}

#[test]
fn an_autopilot_without_the_configured_torque_source_is_refused_with_the_fix() {
    let out = scratch("torque-source").join("out");
    let result = Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args([
            "sim",
            "--scenario",
            "sim2",
            "--autopilot-kind",
            "ardupilot",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(!result.status.success(), "{stderr}");
    for said in [
        "sends no ACTUATOR_OUTPUT_STATUS",
        "mavlink.torque_source = \"servo_output_raw\"",
        "mavlink.torque_source = \"esc_telemetry\"",
        "--config deploy/ardupilot.toml",
    ] {
        assert!(stderr.contains(said), "{said}: {stderr}");
    }
    assert!(!stderr.contains("esc_status"), "{stderr}");
    assert!(!out.exists(), "nothing flown, nothing written");
}
