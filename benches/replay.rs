//! `aadc replay` on a 10-minute recording: the built-in SITL's onboard link (`replay::synth`,
//! what a tlog of a flight with the swing off holds: about 250 frames a second) replayed
//! through the daemon's core with the swing on, the trace, figures and report written.
//! Target: well under a minute. Run: `cargo bench -p aadc --bench replay`.

use std::time::Instant;

use aadc::config::Config;
use aadc::postflight::PoseTorque;
use aadc::replay::drive::{self, ArmAssumption, Options};
use aadc::replay::{input, output, synth};
use sitl::scenario::Scenario;

const SCENARIO: &str = r#"
name = "ten-minutes"
duration_s = 580.0
settle_s = 20.0
load_kg = 0.4
[[disturbance]]
axis = "pitch"
kind = "sine"
amplitude_nm = 1.2
period_s = 30.0
start_s = 5.0
end_s = 575.0
[[disturbance]]
axis = "roll"
kind = "sine"
amplitude_nm = -0.6
period_s = 10.0
start_s = 10.0
end_s = 570.0
"#;

fn main() -> anyhow::Result<()> {
    let scenario = Scenario::from_toml(SCENARIO)?;
    let config = Config::default();
    let t = Instant::now();
    let bytes = synth::record(&scenario, &config, 600.0)?;
    eprintln!(
        "recorded 600 s of the SITL's link: {:.1} MB in {:.1} s",
        bytes.len() as f64 / 1e6,
        t.elapsed().as_secs_f64()
    );
    let dir = std::env::temp_dir().join(format!("aadc-bench-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("ten-minutes.tlog");
    std::fs::write(&path, &bytes)?;
    let mut totals = Vec::new();
    for run in 0..3 {
        let start = Instant::now();
        let decoded = input::read(&path)?;
        let t_decode = start.elapsed().as_secs_f64();
        let options = Options {
            sets: vec![],
            arm: ArmAssumption::Held,
            held_pose: None,
        };
        let replay = drive::replay(&decoded.frames, &config, &options, "ten-minutes.tlog")?;
        let t_core = start.elapsed().as_secs_f64() - t_decode;
        let head = output::ReportHead {
            file: "ten-minutes.tlog",
            command: "cargo bench --bench replay",
            wall_s: start.elapsed().as_secs_f64(),
            decoded: &decoded,
            arm: ArmAssumption::Held,
            held_pose: None,
        };
        output::write(
            output::begin(&dir.join("out"))?,
            &replay,
            &head,
            &PoseTorque::new(&config),
        )?;
        let total = start.elapsed().as_secs_f64();
        println!(
            "run {run}: {} frames, {:.0} s of recording, {} cycles: decode {t_decode:.2} s, core {t_core:.2} s, \
             files and figures {:.2} s, total {total:.2} s",
            decoded.frames.len(),
            replay.span_s,
            replay.rows.len(),
            total - t_decode - t_core
        );
        totals.push(total);
    }
    totals.sort_by(f64::total_cmp);
    println!(
        "replay of a 10-minute tlog: median {:.2} s wall (target: well under 60 s)",
        totals[1]
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
