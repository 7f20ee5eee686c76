//! `dxl-mockbus` refuses a bus it cannot simulate before it says `ready`, naming the flag.

use std::process::Command;

fn refused(args: &[&str]) -> String {
    let dir = std::env::temp_dir().join(format!("dxl-mockbus-cli-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_dxl-mockbus"))
        .arg("--link")
        .arg(dir.join("tty"))
        .args(args)
        .output()
        .unwrap();
    assert!(!out.status.success(), "{args:?} was accepted");
    assert!(!String::from_utf8_lossy(&out.stdout).contains("ready"));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_bus_it_cannot_simulate_is_refused_naming_the_flag() {
    let err = refused(&["--ids", "11,12,11"]);
    assert!(
        err.contains("--ids: 11 is given twice (entries 1 and 3)"),
        "{err}"
    );
    let err = refused(&["--ids", "11,253"]);
    assert!(
        err.contains("--ids: 253 is not a servo ID (0-252)"),
        "{err}"
    );
    let err = refused(&["--baud", "115201"]);
    assert!(err.contains("--baud 115201"), "{err}");
}
