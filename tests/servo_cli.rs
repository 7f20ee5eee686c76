//! `aadc servo` refuses a bad flag before it opens the bus.

use std::process::Command;

#[test]
fn a_baud_rate_the_servos_cannot_run_at_is_refused_by_the_configuration_rule() {
    for baud in ["0", "12345"] {
        let run = Command::new(env!("CARGO_BIN_EXE_aadc"))
            .args([
                "servo",
                "--servo",
                "/nonexistent/ttyDXL",
                "--baud",
                baud,
                "ping",
                "11",
            ])
            .output()
            .unwrap();
        assert!(!run.status.success());
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(
            stderr.contains("--baud")
                && stderr.contains("servos.baud")
                && stderr.contains("57600")
                && stderr.contains(&format!("got {baud}")),
            "{stderr}"
        );
        assert!(
            !stderr.contains("cannot open"),
            "checked before the port: {stderr}"
        );
    }
}
