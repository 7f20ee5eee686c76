//! The output directories of `aadc sim` and `aadc sweep` as a careless user meets them: a run
//! into a directory of an earlier one leaves none of the earlier run's files that it would
//! not replace, and a run stopped by Ctrl-C leaves no file that says "complete" (`report.md`,
//! a campaign's `sweep.json`) and says so.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aadc-out-dirs-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn aadc(args: &[&str], out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn scenario(dir: &Path, duration_s: f64) -> String {
    let path = dir.join(format!("s{duration_s}.toml"));
    std::fs::write(
        &path,
        format!("name = \"s\"\nduration_s = {duration_s}\nsettle_s = 1.0\nload_kg = 0.0\n"),
    )
    .unwrap();
    path.display().to_string()
}

#[test]
fn a_single_run_after_a_compare_run_leaves_no_comparison_behind() {
    let dir = scratch("layout");
    let short = scenario(&dir, 1.0);
    let out = dir.join("out");
    let compare = aadc(&["sim", "--scenario", &short, "--mode", "compare"], &out);
    assert!(compare.status.success(), "{compare:?}");
    assert!(out.join("comparison.json").exists() && out.join("aadc/metrics.json").exists());
    let single = aadc(&["sim", "--scenario", &short, "--mode", "no-swing"], &out);
    assert!(single.status.success(), "{single:?}");
    for stale in ["comparison.json", "aadc", "no-swing"] {
        assert!(
            !out.join(stale).exists(),
            "{stale} of the compare run is left"
        );
    }
    assert!(out.join("metrics.json").exists() && out.join("report.md").exists());
    // And back: the single run's files go.
    let compare = aadc(&["sim", "--scenario", &short, "--mode", "compare"], &out);
    assert!(compare.status.success(), "{compare:?}");
    assert!(!out.join("metrics.json").exists() && !out.join("trace.csv").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Starts `aadc ARGS --out OUT` over an earlier run's `markers`, waits until it has removed
/// them (it has begun), interrupts it, and returns its exit code and standard error.
fn interrupt(args: &[&str], out: &Path, markers: &[&str]) -> (Option<i32>, String) {
    std::fs::create_dir_all(out).unwrap();
    for m in markers {
        std::fs::write(out.join(m), "an earlier run's").unwrap();
    }
    let child = Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args(args)
        .arg("--out")
        .arg(out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while markers.iter().any(|m| out.join(m).exists()) {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the earlier run's {markers:?} are still there after 60 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let done = child.wait_with_output().unwrap();
    (
        done.status.code(),
        String::from_utf8_lossy(&done.stderr).into_owned(),
    )
}

fn no_partial_files(out: &Path) {
    let partial: Vec<String> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect();
    assert!(partial.is_empty(), "{partial:?}");
}

#[test]
fn an_interrupted_sim_leaves_no_report_and_says_so() {
    let dir = scratch("sim");
    let long = scenario(&dir, 3000.0);
    let out = dir.join("out");
    let (code, stderr) = interrupt(
        &["sim", "--scenario", &long, "--mode", "compare"],
        &out,
        &["report.md", "metrics.json"],
    );
    assert_eq!(code, Some(130), "{stderr}");
    assert!(
        stderr.contains("interrupted") && stderr.contains("no complete result"),
        "{stderr}"
    );
    assert!(!out.join("report.md").exists());
    no_partial_files(&out);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_interrupted_sweep_leaves_no_sweep_json_and_says_so() {
    let dir = scratch("sweep");
    let out = dir.join("out");
    let (code, stderr) = interrupt(
        &["sweep", "--count", "1000", "--jobs", "1"],
        &out,
        &["report.md", "sweep.json"],
    );
    assert_eq!(code, Some(130), "{stderr}");
    assert!(stderr.contains("no complete campaign"), "{stderr}");
    assert!(!out.join("sweep.json").exists() && !out.join("report.md").exists());
    no_partial_files(&out);
    std::fs::remove_dir_all(&dir).unwrap();
}
