//! `aadc replay FILE.tlog --out DIR`: a recorded autopilot stream through the daemon's core
//! offline, to see what the daemon would have done (with other gains, say).

use std::path::PathBuf;
use std::time::Instant;

use crate::config::Config;
use crate::postflight::PoseTorque;
use crate::replay::drive::{self, ArmAssumption, Options};
use crate::replay::{input, output};

/// Arguments of `aadc replay`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording: a `.tlog` from `aadc run`, MAVProxy (`mav.tlog`), QGroundControl or
    /// pymavlink, MAVLink 1 or 2.
    #[arg(value_name = "FILE.tlog")]
    pub tlog: PathBuf,
    /// Where to write trace.csv, solve_times.csv, the PNGs and report.md (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The daemon's configuration (default: the built-in one, as `aadc config` prints it).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// A daemon parameter for the whole replay, checked as a PARAM_SET is (repeatable), e.g.
    /// `--set AADC_ESO_W_R=12`. AADC_ENABLE is 1 unless set here.
    #[arg(long = "set", value_name = "NAME=VALUE", value_parser = parse_set)]
    pub sets: Vec<(String, f32)>,
    /// Where the arm was (the recording has no servo replies): `held` at the home pose (a
    /// flight with AADC_ENABLE = 0), or `follows` every goal the replayed daemon commands.
    #[arg(long, value_enum, default_value = "held")]
    pub arm: ArmAssumption,
    /// With `--arm held`: the pose the arm stood at, rad (default: the configured home pose),
    /// e.g. `0,0,0,0` for a recording made without the daemon holding the arm.
    #[arg(long, value_name = "Q1,Q2,Q3,Q4", value_parser = parse_pose)]
    pub arm_pose: Option<[f64; 4]>,
}

fn parse_pose(s: &str) -> Result<[f64; 4], String> {
    let q: Vec<f64> = s
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .map_err(|_| format!("`{v}` is not a number"))
        })
        .collect::<Result<_, _>>()?;
    let q: [f64; 4] = q
        .try_into()
        .map_err(|_| format!("`{s}`: four joint angles in rad, e.g. 0,-1,1,0"))?;
    if q.iter().any(|v| !v.is_finite()) {
        return Err(format!("`{s}`: joint angles must be finite"));
    }
    Ok(q)
}

fn parse_set(s: &str) -> Result<(String, f32), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}`: expected NAME=VALUE, e.g. AADC_ESO_W_R=12"))?;
    let name = name.trim().to_ascii_uppercase();
    if crate::core::params::index_of(&name).is_none() {
        let known: Vec<&str> = crate::core::params::PARAMS.iter().map(|p| p.name).collect();
        return Err(format!(
            "unknown parameter `{name}` (the daemon's are {})",
            known.join(", ")
        ));
    }
    let value: f32 = value
        .trim()
        .parse()
        .map_err(|_| format!("`{value}` is not a number"))?;
    Ok((name, value))
}

/// Runs `aadc replay`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    let config = Config::load_or_default(args.config.as_deref())?;
    let file = args.tlog.display().to_string();
    let decoded = input::read(&args.tlog)?;
    for w in &decoded.warnings {
        eprintln!("aadc: warning: {w}");
    }
    let options = Options {
        sets: args.sets.clone(),
        arm: args.arm,
        held_pose: args.arm_pose,
    };
    // A recording that cannot be replayed is refused before DIR is touched.
    let replay = drive::replay(&decoded.frames, &config, &options, &file)?;
    let out = output::begin(&args.out)?;
    crate::outdir::say_on_interrupt(&format!(
        "aadc: interrupted: {} holds no complete replay (its report.md is written last)",
        args.out.display()
    ));
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let head = output::ReportHead {
        file: &file,
        command: &command,
        wall_s: started.elapsed().as_secs_f64(),
        decoded: &decoded,
        arm: args.arm,
        held_pose: args.arm_pose,
    };
    output::write(out, &replay, &head, &PoseTorque::new(&config))?;
    eprintln!(
        "aadc: replayed {:.1} s of {} in {:.2} s; wrote {}",
        replay.span_s,
        file,
        started.elapsed().as_secs_f64(),
        args.out.join("report.md").display()
    );
    Ok(())
}
