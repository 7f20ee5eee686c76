//! `aadc solve` and `aadc model` end to end: the real binary over stdin/stdout.

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};

fn aadc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_aadc"))
}

#[test]
fn solve_answers_each_line_in_order_and_survives_malformed_lines() {
    // No wall-clock budget: the debug binary is slow, and the answers should not depend on it.
    let dir = std::env::temp_dir().join(format!("aadc-solve-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("aadc.toml");
    std::fs::write(&config, "[solver]\nmax_time_us = 0\n").unwrap();
    let mut child = aadc()
        .args(["solve", "--config"])
        .arg(&config)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut ask = |line: &[u8]| -> serde_json::Value {
        stdin.write_all(line).unwrap();
        stdin.write_all(b"\n").unwrap();
        stdin.flush().unwrap();
        // Each answer is flushed before the next request is sent: the tool streams.
        let mut answer = String::new();
        stdout.read_line(&mut answer).unwrap();
        serde_json::from_str(&answer).unwrap()
    };
    let ok = ask(br#"{"tau_target": [0.2, -0.4, 0.0], "q_now": [0, 0, 0, 0], "load_kg": 0.4}"#);
    assert_eq!(ok["status"], "solved", "{ok}");
    let q: Vec<f64> = serde_json::from_value(ok["q"].clone()).unwrap();
    let tau: Vec<f64> = serde_json::from_value(ok["tau"].clone()).unwrap();
    assert_eq!((q.len(), tau.len()), (4, 3));
    assert!(ok["objective"].as_f64().unwrap() >= 0.0);
    assert!(ok["iterations"].as_u64().unwrap() >= 1);
    assert!(ok["solve_us"].as_f64().unwrap() > 0.0);

    // The torque reported is the model's at the q reported.
    let model = ask_model(&q, 0.4);
    let model_tau: Vec<f64> = serde_json::from_value(model["tau"].clone()).unwrap();
    for k in 0..3 {
        assert!((model_tau[k] - tau[k]).abs() < 1e-12);
    }

    let bad = ask(b"{this is not json");
    assert!(
        bad["error"].as_str().unwrap().contains("malformed"),
        "{bad}"
    );
    let missing = ask(br#"{"tau_target": [0.2, -0.4, 0.0]}"#);
    assert!(
        missing["error"].as_str().unwrap().contains("q_now"),
        "{missing}"
    );
    let unknown = ask(br#"{"tau_target": [0, 0, 0], "q_now": [0, 0, 0, 0], "lod_kg": 1}"#);
    assert!(
        unknown["error"].as_str().unwrap().contains("lod_kg"),
        "{unknown}"
    );
    let negative = ask(br#"{"tau_target": [0, 0, 0], "q_now": [0, 0, 0, 0], "load_kg": -1}"#);
    assert!(
        negative["error"].as_str().unwrap().contains("load_kg"),
        "{negative}"
    );

    // Optional fields are honoured: a huge torque weight and tiny step weight reach the target.
    let custom = ask(
        br#"{"tau_target": [0.05, -0.3, 0.0], "q_now": [0, 0, 0, 0], "gravity_body": [0, 0, 9.81], "w1": [1000, 1000, 1000], "w2": [0.01, 0.01, 0.01, 0.01]}"#,
    );
    let tau: Vec<f64> = serde_json::from_value(custom["tau"].clone()).unwrap();
    assert!(
        (tau[0] - 0.05).abs() < 1e-3 && (tau[1] + 0.3).abs() < 1e-3,
        "{custom}"
    );

    // A line that is not UTF-8 is one more bad line, not the end of the stream.
    let not_utf8 = ask(b"{\"tau_target\": [0, 0, 0], \xff\xfe}");
    assert!(
        not_utf8["error"]
            .as_str()
            .unwrap()
            .contains("invalid UTF-8 at byte 26"),
        "{not_utf8}"
    );

    // And the stream goes on after errors.
    let again = ask(br#"{"tau_target": [0.0, 0.0, 0.0], "q_now": [0.1, -0.2, 0.3, 0.1]}"#);
    assert_eq!(again["status"], "solved", "{again}");
    drop(stdin);
    assert!(child.wait().unwrap().success());
    std::fs::remove_dir_all(&dir).unwrap();
}

fn ask_model(q: &[f64], load: f64) -> serde_json::Value {
    let q = q
        .iter()
        .map(|v| format!("{v:e}"))
        .collect::<Vec<_>>()
        .join(",");
    let out = succeed(aadc().args(["model", "--q", &q, "--load", &load.to_string()]));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Runs `cmd`, which must exit 0.
fn succeed(cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn model_prints_the_method_md_check_values() {
    let v = ask_model(&[0.0; 4], 0.4);
    let tau: Vec<f64> = serde_json::from_value(v["tau"].clone()).unwrap();
    assert!(
        (tau[0] - 0.00159).abs() < 6e-6 && (tau[1] + 1.53861).abs() < 6e-6,
        "{v}"
    );
    let coms: Vec<Vec<f64>> = serde_json::from_value(v["link_coms"].clone()).unwrap();
    assert_eq!(coms.len(), 4);
    assert!((coms[3][2] - 0.27756).abs() < 6e-6);
    let com: Vec<f64> = serde_json::from_value(v["com"].clone()).unwrap();
    assert_eq!(com.len(), 3);
}

#[test]
fn model_and_config_reject_bad_input_with_a_message() {
    let out = aadc().args(["model", "--q", "0,0,0"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected 4"));
    let out = aadc()
        .args(["model", "--q", "0,0,0,0", "--load", "1e308"])
        .output()
        .unwrap();
    assert!(
        !out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("--load: a payload of 1e308 kg"));
    assert!(out.stdout.is_empty(), "no JSON with nulls");

    let dir = std::env::temp_dir().join(format!("aadc-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bad.toml");
    std::fs::write(&file, "[solver]\nw1 = [1.0, 1.0]\n").unwrap();
    let out = aadc()
        .args(["config", "--config"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("solver.w1"),
        "{err}"
    );

    // `aadc config` refuses the signing key file `aadc run` would refuse.
    let key = dir.join("short.key");
    std::fs::write(&key, "0123abcd\n").unwrap();
    let keyed = dir.join("keyed.toml");
    std::fs::write(
        &keyed,
        format!(
            "[mavlink]\nsigning_key_file = {:?}\n",
            key.display().to_string()
        ),
    )
    .unwrap();
    let out = aadc()
        .args(["config", "--config"])
        .arg(&keyed)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("keyed.toml")
            && err.contains("mavlink.signing_key_file")
            && err.contains("short.key")
            && err.contains("64 hexadecimal"),
        "{err}"
    );

    // The printed default is itself a valid configuration file.
    let printed = aadc().arg("config").output().unwrap();
    assert!(printed.status.success());
    let good = dir.join("good.toml");
    std::fs::write(&good, &printed.stdout).unwrap();
    let out = succeed(aadc().args(["config", "--config"]).arg(&good));
    assert_eq!(out.stdout, printed.stdout);
    std::fs::remove_dir_all(&dir).unwrap();
}
