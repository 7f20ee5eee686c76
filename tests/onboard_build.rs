//! The onboard build (`--no-default-features`, what `deploy/` and `tests/aarch64-check`
//! build for the companion computer) compiles neither the simulation nor its figures: the
//! `sitl` crate, `plotters` and `indicatif` stay behind the `sim` feature. Read from
//! `cargo tree` on the lock file (no build, a fraction of a second), against the default
//! build, which must list them, so that a renamed crate cannot make the check pass vacuously.

use std::collections::BTreeSet;
use std::process::Command;

/// The simulation-only crates.
const SIM_ONLY: [&str; 3] = ["sitl", "plotters", "indicatif"];

/// The names of the crates `aadc` compiles with `features` (normal dependencies only: build
/// scripts' and tests' crates do not go into the binary).
fn compiled_crates(features: &[&str]) -> BTreeSet<String> {
    let out = Command::new(env!("CARGO"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "tree",
            "-p",
            "aadc",
            "-e",
            "normal",
            "--locked",
            "--offline",
        ])
        .args(["--prefix", "none", "--format", "{p}"])
        .args(features)
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("cargo tree prints UTF-8")
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect()
}

#[test]
fn the_onboard_build_compiles_no_simulation_crate() {
    let default = compiled_crates(&[]);
    for name in SIM_ONLY {
        assert!(
            default.contains(name),
            "the default build should compile {name}: {default:?}"
        );
    }
    let onboard = compiled_crates(&["--no-default-features"]);
    assert!(onboard.contains("aadc") && onboard.contains("dynamixel"));
    let leaked: Vec<&str> = SIM_ONLY
        .into_iter()
        .filter(|n| onboard.contains(*n))
        .collect();
    assert!(leaked.is_empty(), "the onboard build compiles {leaked:?}");
}
