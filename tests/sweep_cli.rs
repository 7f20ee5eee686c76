//! `aadc sweep` as a user runs it: a campaign cut into shards and merged writes exactly what
//! the unsharded campaign writes, a worst case re-runs to the same ratio under `aadc sim`, a
//! directory of scenario files is a campaign too, and bad input says what is wrong. The
//! scenarios are short (2 s settling, 4 s measured) so this runs in seconds even in debug.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn aadc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args(args)
        .output()
        .expect("aadc runs")
}

fn ok(args: &[&str]) -> String {
    let out = aadc(args);
    assert!(
        out.status.success(),
        "aadc {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn failure(args: &[&str]) -> String {
    let out = aadc(args);
    assert!(!out.status.success(), "aadc {args:?} should fail");
    String::from_utf8(out.stderr).unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aadc-sweep-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const SHORT: [&str; 8] = [
    "--family-set",
    "duration_s=4",
    "--family-set",
    "settle_s=2",
    "--family-set",
    "drop_at_s=[1.0, 3.0]",
    "--family-set",
    "min_active_s=1.5",
];

fn campaign(out: &Path, extra: &[&str]) -> String {
    let mut args = vec!["sweep", "--count", "5", "--seed", "9", "--worst", "3"];
    args.extend(SHORT);
    args.extend(["--set", "servos.max_joint_accel_rad_s2=3"]);
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend(extra);
    ok(&args)
}

/// Every file under `dir`, relative, with its bytes.
fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                files.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    files.sort();
    files
}

/// `other` holds the same files as `whole`, byte for byte.
fn same_files(whole: &Path, other: &Path, what: &str) {
    let (a, b) = (tree(whole), tree(other));
    assert_eq!(
        a.iter().map(|f| &f.0).collect::<Vec<_>>(),
        b.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(
            x == y,
            "{name} differs between the {what} and the whole campaign"
        );
    }
}

fn summary_line(stdout: &str) -> serde_json::Value {
    let last = stdout.lines().last().unwrap();
    let json = last.strip_prefix("sweep-summary ").expect("a summary line");
    serde_json::from_str(json).unwrap()
}

/// Flies the scenario file `scenario` (a campaign's worst case or a diff's loss) with the
/// `aadc sim` command its comment line beginning `marker` gives, in the directory `dir` that
/// command's files are named from (THIS_FILE is the file), and returns its max-offset ratio
/// beside the one `sweep_json` recorded for the case of that name.
fn fly_again(
    scenario: &Path,
    marker: &str,
    dir: &Path,
    sweep_json: &Path,
) -> (serde_json::Value, serde_json::Value) {
    let text = std::fs::read_to_string(scenario).unwrap();
    let name = text
        .lines()
        .find_map(|l| l.strip_prefix("name = "))
        .unwrap()
        .trim_matches('"');
    let command = text
        .lines()
        .find_map(|l| l.strip_prefix(marker))
        .unwrap_or_else(|| panic!("no `{marker}` line in {}", scenario.display()));
    let args: Vec<String> = command
        .split_whitespace()
        .skip_while(|w| *w != "aadc")
        .skip(1)
        .map(|w| match w {
            "THIS_FILE" => scenario.display().to_string(),
            w => w.to_string(),
        })
        .collect();
    let out = args[args.iter().position(|a| a == "--out").expect("an --out") + 1].clone();
    let run = Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args(&args)
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "`{command}` failed: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    let recorded: serde_json::Value =
        serde_json::from_slice(&std::fs::read(sweep_json).unwrap()).unwrap();
    let case = recorded["cases"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap();
    let comparison: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join(out).join("comparison.json")).unwrap())
            .unwrap();
    (
        comparison["max_horizontal_offset_m"].clone(),
        case["comparison"]["max_horizontal_offset_m"].clone(),
    )
}

#[test]
fn sharded_and_merged_is_the_unsharded_campaign() {
    let dir = scratch("shards");
    let whole = dir.join("whole");
    // Its commands 1 ms late: a worst case's re-run command must say so to fly it again.
    let stdout = campaign(&whole, &["--jobs", "2", "--command-latency-ms", "1"]);
    let summary = summary_line(&stdout);
    assert_eq!(summary["summary"]["cases"], 5);
    assert!(summary["compare_runs_per_s"].as_f64().unwrap() > 0.0);
    // Shards on one thread each, merged in another order than they were flown.
    let shards: Vec<PathBuf> = (0..3).map(|k| dir.join(format!("shard{k}"))).collect();
    for (k, s) in shards.iter().enumerate() {
        let shard = format!("{k}/3");
        campaign(
            s,
            &[
                "--shard",
                &shard,
                "--jobs",
                "1",
                "--command-latency-ms",
                "1",
            ],
        );
    }
    let merged = dir.join("merged");
    let jsons: Vec<String> = shards
        .iter()
        .rev()
        .map(|s| s.join("sweep.json").display().to_string())
        .collect();
    let mut args = vec![
        "sweep",
        "merge",
        "--worst",
        "3",
        "--out",
        merged.to_str().unwrap(),
    ];
    args.extend(jsons.iter().map(String::as_str));
    let merged_stdout = ok(&args);
    same_files(&whole, &merged, "merged");
    assert_eq!(summary_line(&merged_stdout)["summary"], summary["summary"]);
    let report = std::fs::read_to_string(whole.join("report.md")).unwrap();
    assert!(
        report.contains("servos.max_joint_accel_rad_s2 = 3.0"),
        "{report}"
    );

    // The worst case re-runs under `aadc sim` to the ratio the campaign recorded.
    let worst = std::fs::read_dir(whole.join("worst"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .min()
        .unwrap();
    let (flown, recorded) = fly_again(&worst, "# Re-run: ", &whole, &whole.join("sweep.json"));
    assert_eq!(flown, recorded);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_directory_of_scenarios_is_a_campaign() {
    let dir = scratch("dir");
    let scenarios = dir.join("scenarios");
    std::fs::create_dir_all(&scenarios).unwrap();
    std::fs::write(
        scenarios.join("b-gust.toml"),
        "name = \"gust\"\nduration_s = 3.0\nsettle_s = 2.0\nload_kg = 0.4\n\
         [[disturbance]]\naxis = \"pitch\"\nkind = \"turbulence\"\nrms_nm = 0.3\n\
         corner_hz = 0.5\nseed = 5\nstart_s = 0.0\nend_s = 3.0\n",
    )
    .unwrap();
    std::fs::write(
        scenarios.join("a-yaw.toml"),
        "name = \"yaw\"\nduration_s = 3.0\nsettle_s = 2.0\nload_kg = 0.0\n\
         [[disturbance]]\naxis = \"yaw\"\nkind = \"step\"\namplitude_nm = 0.3\n\
         start_s = 0.0\nend_s = 3.0\n",
    )
    .unwrap();
    std::fs::write(scenarios.join("notes.txt"), "not a scenario").unwrap();
    let out = dir.join("out");
    let stdout = ok(&[
        "sweep",
        "--scenarios",
        scenarios.to_str().unwrap(),
        "--case-figures",
        "--out",
        out.to_str().unwrap(),
    ]);
    // Asked for, each case's full `aadc sim` output: both runs of the scored case, the
    // no-swing run alone of the excluded one.
    assert!(out.join("cases/gust/comparison.json").exists());
    assert!(out.join("cases/gust/aadc/trace.csv").exists());
    assert!(out.join("cases/yaw/metrics.json").exists());
    let sweep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("sweep.json")).unwrap()).unwrap();
    let cases = sweep["cases"].as_array().unwrap();
    let names: Vec<&str> = cases.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["yaw", "gust"], "file-name order");
    // Yaw alone barely moves the vehicle: counted, left out, and its AADC run not flown.
    assert!(cases[0]["aadc"].is_null() && cases[0]["comparison"].is_null());
    assert!(!cases[1]["comparison"].is_null());
    assert_eq!(summary_line(&stdout)["summary"]["excluded"], 1);
    assert!(!out.join("family.toml").exists());

    // Bad input names what is wrong.
    std::fs::write(scenarios.join("c-bad.toml"), "name = \"bad\"\n").unwrap();
    let err = failure(&[
        "sweep",
        "--scenarios",
        scenarios.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        err.contains("c-bad.toml") && err.contains("duration_s"),
        "{err}"
    );
    let err = failure(&["sweep", "--shard", "3/3", "--out", out.to_str().unwrap()]);
    assert!(err.contains("--shard `3/3`"), "{err}");
    let err = failure(&[
        "sweep",
        "--set",
        "servos.nope=1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(err.contains("no key `nope`"), "{err}");
    let err = failure(&["sweep", "--jobs", "0", "--out", out.to_str().unwrap()]);
    assert!(err.contains("at least 1 worker thread"), "{err}");
    let err = failure(&["sweep", "--family", "calm", "--out", out.to_str().unwrap()]);
    assert!(err.contains("neither a built-in family"), "{err}");
    let err = failure(&[
        "sweep",
        "merge",
        "--out",
        out.to_str().unwrap(),
        dir.join("missing.json").to_str().unwrap(),
    ]);
    assert!(err.contains("missing.json"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The arguments of a short campaign of `count` cases with `seed` into `out`.
fn campaign_args(out: &Path, count: &str, seed: &str) -> Vec<String> {
    let mut args: Vec<String> = ["sweep", "--count", count, "--seed", seed, "--worst", "3"]
        .map(String::from)
        .to_vec();
    args.extend(SHORT.map(String::from));
    args.extend(["--out".into(), out.display().to_string()]);
    args
}

/// The whole case lines of a campaign's journal, its header first.
fn journal_lines(out: &Path) -> usize {
    std::fs::read_to_string(out.join("cases.partial.jsonl")).map_or(0, |t| t.matches('\n').count())
}

#[test]
fn an_interrupted_campaign_resumes_to_the_uninterrupted_one() {
    let dir = scratch("resume");
    let whole = dir.join("whole");
    let args = campaign_args(&whole, "10", "4");
    let stdout = ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(summary_line(&stdout)["summary"]["cases"], 10);
    assert!(
        !whole.join("cases.partial.jsonl").exists(),
        "removed at the end"
    );

    // Stopped as a cluster's time limit stops it, after a few cases.
    let cut = dir.join("cut");
    let mut args = campaign_args(&cut, "10", "4");
    args.extend(["--jobs".into(), "2".into()]);
    let child = Command::new(env!("CARGO_BIN_EXE_aadc"))
        .args(&args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while journal_lines(&cut) < 4 {
        assert!(started.elapsed().as_secs() < 120, "no 3 cases in 120 s");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let killed = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&killed.stderr);
    assert_eq!(killed.status.code(), Some(128 + 15), "{stderr}");
    assert!(!cut.join("sweep.json").exists() && !cut.join("report.md").exists());
    // The message gives the command that resumes, quoted for the shell.
    assert!(
        stderr.contains("--family-set 'drop_at_s=[1.0, 3.0]'") && stderr.contains(" --resume`"),
        "{stderr}"
    );
    // A kill in the middle of writing a case leaves half a line: ignored.
    let journal = cut.join("cases.partial.jsonl");
    let text = std::fs::read_to_string(&journal).unwrap();
    let last = text.lines().last().unwrap();
    std::fs::write(&journal, format!("{text}{}", &last[..last.len() / 2])).unwrap();
    let kept = text.lines().count() - 1;

    args.push("--resume".into());
    let resumed = aadc(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert!(resumed.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "resuming: {kept} cases flown before, {} to fly",
            10 - kept
        )),
        "{stderr}"
    );
    same_files(&whole, &cut, "resumed");
    // The throughput counts what this invocation flew, the statistics the whole campaign.
    let line = summary_line(&String::from_utf8_lossy(&resumed.stdout));
    assert_eq!(line["summary"]["cases"], 10);
    assert_eq!(line["cases_resumed"], kept);
    assert_eq!(line["cases_flown"], 10 - kept);
    let rate = line["compare_runs_per_s"].as_f64().unwrap() * line["wall_s"].as_f64().unwrap();
    assert!((rate - (10 - kept) as f64).abs() < 1e-6, "{line}");
    // Its simulation runs, from sweep.json: no swing for each flown case, AADC unless left out.
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cut.join("sweep.json")).unwrap()).unwrap();
    let kept_indices: Vec<u64> = text
        .lines()
        .skip(1)
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["index"]
                .as_u64()
                .unwrap()
        })
        .collect();
    let runs: usize = file["cases"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| !kept_indices.contains(&c["index"].as_u64().unwrap()))
        .map(|c| 1 + usize::from(!c["aadc"].is_null()))
        .sum();
    assert_eq!(line["sim_runs_flown"], runs);

    // A finished campaign resumes to itself, flying nothing.
    let again = aadc(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(
        stderr.contains("resuming: 10 cases flown before, 0 to fly"),
        "{stderr}"
    );
    let line = summary_line(&String::from_utf8_lossy(&again.stdout));
    assert_eq!(
        (
            &line["cases_flown"],
            &line["cases_resumed"],
            &line["sim_runs_flown"]
        ),
        (&0.into(), &10.into(), &0.into()),
        "{line}"
    );
    same_files(&whole, &cut, "resumed again");

    // Another campaign in the directory is refused, naming what differs; nothing is removed.
    let mut other = campaign_args(&cut, "10", "5");
    other.extend(["--set".into(), "servos.max_joint_accel_rad_s2=3".into()]);
    other.push("--resume".into());
    let err = failure(&other.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        err.contains("seed: 4 there, 5 here")
            && err.contains("servos.max_joint_accel_rad_s2 = 5.0 there, 3.0 here"),
        "{err}"
    );
    same_files(&whole, &cut, "refused");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Two campaigns of the same cases, the second with a slower arm: `aadc sweep diff` pairs them,
/// its distributions are each campaign's own, a loss it writes flies under `aadc sim` to the
/// ratio NEW recorded, and campaigns of other cases are refused with the fix.
#[test]
fn a_diff_pairs_the_cases_and_its_losses_fly_again() {
    let dir = scratch("diff");
    let (base, new) = (dir.join("base"), dir.join("new"));
    let base_summary = summary_line(&campaign(&base, &[]));
    let new_summary = summary_line(&campaign(
        &new,
        &["--set", "servos.max_joint_accel_rad_s2=1"],
    ));
    let out = dir.join("diff");
    let stdout = ok(&[
        "sweep",
        "diff",
        base.to_str().unwrap(),
        new.join("sweep.json").to_str().unwrap(),
        "--tolerance",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    let last = stdout.lines().last().unwrap();
    let diff: serde_json::Value =
        serde_json::from_str(last.strip_prefix("sweep-diff ").expect("a diff line")).unwrap();
    let differences = diff["differences"].to_string();
    assert!(
        differences.contains("servos.max_joint_accel_rad_s2 = 3.0 there, 1.0 here"),
        "{differences}"
    );
    let scored = |s: &serde_json::Value| s["summary"]["scored"].as_u64().unwrap();
    assert_eq!(
        scored(&base_summary),
        scored(&new_summary),
        "the same cases"
    );
    assert_eq!(diff["paired"].as_u64().unwrap(), scored(&base_summary));
    let offset = &diff["figures"][0];
    assert_eq!(offset["field"], "max_horizontal_offset_m");
    assert_eq!(
        offset["base"]["median"],
        base_summary["summary"]["ratios"]["max_horizontal_offset_m"]["median"]
    );
    assert_eq!(
        offset["new"]["median"],
        new_summary["summary"]["ratios"]["max_horizontal_offset_m"]["median"]
    );
    let counted = ["better", "same", "worse"]
        .iter()
        .map(|k| offset[k].as_u64().unwrap())
        .sum::<u64>();
    assert_eq!(counted, scored(&base_summary));
    for f in [
        "diff.md",
        "diff.json",
        "cdf.png",
        "change.png",
        "base.toml",
        "new.toml",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }

    // A slower arm loses somewhere; its worst loss flies again to NEW's ratio.
    assert!(offset["worse"].as_u64().unwrap() > 0, "{offset}");
    let loss = std::fs::read_dir(out.join("losses"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .min()
        .unwrap();
    let (flown, recorded_ratio) =
        fly_again(&loss, "# and as NEW did:", &out, &new.join("sweep.json"));
    assert_eq!(flown, recorded_ratio);
    let recorded: serde_json::Value =
        serde_json::from_slice(&std::fs::read(new.join("sweep.json")).unwrap()).unwrap();

    // --check fails on a case that became worse than no swing (here one edited to be).
    let mut edited = recorded.clone();
    let scored_case = (0..5)
        .find(|&i| {
            let case = &recorded["cases"][i];
            let r = &case["comparison"]["max_horizontal_offset_m"];
            let spun = case["no_swing"]["max_yaw_rate_rad_s"].as_f64().unwrap() > 3.0;
            !spun && r.as_f64().is_some_and(|r| r <= 1.0)
        })
        .expect("a scored case no worse than no swing");
    edited["cases"][scored_case]["comparison"]["max_horizontal_offset_m"] = 1.5.into();
    let edited_path = dir.join("edited.json");
    std::fs::write(&edited_path, serde_json::to_vec(&edited).unwrap()).unwrap();
    let check = |new_json: &Path| {
        aadc(&[
            "sweep",
            "diff",
            new.to_str().unwrap(),
            new_json.to_str().unwrap(),
            "--check",
            "--out",
            dir.join("checked").to_str().unwrap(),
        ])
    };
    assert!(check(&new.join("sweep.json")).status.success());
    let err = String::from_utf8(check(&edited_path).stderr).unwrap();
    assert!(err.contains("--check: 1 case(s)"), "{err}");

    // A campaign whose case 2 flew another scenario is not a pair.
    let mut other = recorded.clone();
    other["cases"][2]["scenario"] = "name = \"else\"\n".into();
    let other_path = dir.join("other.json");
    std::fs::write(&other_path, serde_json::to_vec(&other).unwrap()).unwrap();
    let err = failure(&[
        "sweep",
        "diff",
        base.to_str().unwrap(),
        other_path.to_str().unwrap(),
        "--out",
        dir.join("refused").to_str().unwrap(),
    ]);
    assert!(
        err.contains("did not fly the same cases") && err.contains("case 2"),
        "{err}"
    );
    assert!(
        !dir.join("refused").exists(),
        "nothing written for a refusal"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
