//! `aadc sim`: a scenario flown on the built-in SITL with the daemon's core in the loop, in
//! one mode or both, scored, plotted and reported into `--out DIR`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use sitl::autopilot::Controller;
use sitl::scenario::Scenario;

use crate::sim::Mode;
use crate::sim::output::{self, ScenarioSummary};
use crate::sim::progress::ProgressBoard;
use crate::sim::runner;

/// Which runs to make.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// The swing enabled.
    Aadc,
    /// The control group: AADC_ENABLE = 0, the arm held at its pose.
    NoSwing,
    /// Both, with comparison.json and overlaid figures.
    Compare,
}

impl ModeArg {
    fn modes(self) -> &'static [Mode] {
        match self {
            ModeArg::Aadc => &[Mode::Aadc],
            ModeArg::NoSwing => &[Mode::NoSwing],
            ModeArg::Compare => &[Mode::NoSwing, Mode::Aadc],
        }
    }
}

/// The autopilot the simulated vehicle plays unless `--autopilot-kind` says otherwise.
const DEFAULT_AUTOPILOT_KIND: &str = "px4";

/// Arguments of `aadc sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A built-in scenario (`sim1`: payload release, `sim2`: lumped disturbance) or a scenario
    /// TOML file.
    #[arg(long, value_name = "NAME|FILE")]
    pub scenario: String,
    /// `aadc`, `no-swing`, or `compare` (both).
    #[arg(long, value_enum, default_value = "compare")]
    pub mode: ModeArg,
    /// Where to write metrics, traces, figures and the report (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The daemon's configuration (default: the built-in one, as `aadc config` prints it).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The autopilot the simulated vehicle plays, as `aadc-sitl --autopilot-kind`: px4 (the
    /// default: the paper vehicle, ACTUATOR_OUTPUT_STATUS in µs with PWM linear in rotor
    /// speed, which the default `vehicle.thrust_model = "speed_linear"` reads) or ardupilot
    /// (SERVO_OUTPUT_RAW and ESC_TELEMETRY_1_TO_4, ArduPilot's MOT_* defaults).
    #[arg(long, default_value = DEFAULT_AUTOPILOT_KIND, value_parser = ["px4", "ardupilot"])]
    pub autopilot_kind: String,
    /// One of the simulated autopilot's parameters, NAME=VALUE (repeatable), as `aadc-sitl --param`.
    #[arg(long = "param", value_name = "NAME=VALUE")]
    pub params: Vec<String>,
    /// Calibrate in the pre-roll: hover with the swing off until the daemon offers its hover
    /// calibration, apply it (AADC_KF_SCALE, AADC_TAU_OFS_R/_P) as an operator would, then
    /// set AADC_ENABLE.
    #[arg(long)]
    pub hover_calibration: bool,
    /// The SITL autopilot cascade: `paper`, `px4` or `ardupilot` (default: the scenario's
    /// `controller`, else `paper`).
    #[arg(long, value_name = "NAME")]
    pub controller: Option<Controller>,
    /// The rig's command latency, ms: the daemon's servo bytes reach the bus this long after
    /// the sample they answer (a companion computer's cycle time plus its USB adapter's
    /// write latency; the in-process daemon's own turn takes no time). On the plant's 1 ms
    /// step.
    #[arg(long, value_name = "MS", default_value_t = 0.0)]
    pub command_latency_ms: f64,
}

/// Runs `aadc sim`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    let mut scenario = Scenario::load(&args.scenario)
        .with_context(|| format!("loading scenario `{}`", args.scenario))?;
    if let Some(c) = args.controller {
        scenario.controller = c;
    }
    let kind = args
        .autopilot_kind
        .parse::<sitl::mav::AutopilotKind>()
        .map_err(|e| anyhow::anyhow!("the simulated autopilot: {e}"))?;
    let setup = runner::Setup::new(&scenario, args.config.as_deref())?
        .with_operator(runner::OperatorView {
            hover_calibration: args.hover_calibration,
            ..Default::default()
        })
        .with_autopilot_kind(kind, &args.params)?
        .with_command_latency_ms(args.command_latency_ms)?;
    let modes = args.mode.modes();
    let out = output::begin(&args.out, modes.len() > 1)?;
    crate::outdir::say_on_interrupt(&format!(
        "aadc: interrupted: {} holds no complete result (its report.md is written last)",
        args.out.display()
    ));
    let board = ProgressBoard::new();
    let records = runner::run_all(&setup, args.mode.modes(), &board)?;
    let summary = ScenarioSummary::of(&scenario);
    let command = format!(
        "aadc sim --scenario {} --mode {}{}{} --out {}{}{}",
        args.scenario,
        match args.mode {
            ModeArg::Compare => "compare",
            _ => modes[0].as_str(),
        },
        args.controller
            .map_or(String::new(), |c| format!(" --controller {c}")),
        runner::latency_flag(args.command_latency_ms),
        args.out.display(),
        args.config
            .as_ref()
            .map_or(String::new(), |c| format!(" --config {}", c.display())),
        if args.hover_calibration {
            " --hover-calibration"
        } else {
            ""
        }
    ) + &autopilot_flags(&args.autopilot_kind, &args.params);
    let written = output::write(
        out,
        &summary,
        &records,
        setup.rotor_drag(),
        (setup.config.arm.q_min_rad, setup.config.arm.q_max_rad),
        &command,
        started,
    )?;
    for r in &records {
        if let Some((t, e)) = r.hover_calibration {
            println!(
                "{:>8}: hover calibration at {t:.2} s: AADC_KF_SCALE {:.4}, AADC_TAU_OFS_R {:.4} N·m, AADC_TAU_OFS_P {:.4} N·m",
                r.mode.as_str(),
                e.kf_scale,
                e.tau_offset_nm[0],
                e.tau_offset_nm[1]
            );
        }
    }
    print_summary(&written, &args.out, started);
    Ok(())
}

/// `--autopilot-kind` (unless the default) and each `--param`, as the command gave them, for
/// the command `report.md` says repeats the run.
fn autopilot_flags(kind: &str, params: &[String]) -> String {
    let kind = match kind {
        DEFAULT_AUTOPILOT_KIND => String::new(),
        other => format!(" --autopilot-kind {other}"),
    };
    params.iter().fold(kind, |s, p| s + " --param " + p)
}

fn print_summary(written: &output::Written, out: &std::path::Path, started: Instant) {
    for m in &written.metrics {
        println!(
            "{:>8}: max offset {:.3} m, RMS offset {:.3} m, control torque {:.3} N·m, rotor energy {:.1} J",
            m.mode,
            m.max_horizontal_offset_m,
            m.rms_horizontal_offset_m,
            m.mean_abs_control_torque_nm,
            m.rotor_energy_j
        );
    }
    if let Some(c) = &written.comparison {
        for (t, r, met) in crate::sim::targets::judge(c) {
            println!(
                "  {} aadc/no-swing = {} (target {}): {}",
                t.field,
                r.map_or("undefined".into(), |r| format!("{r:.3}")),
                t.describe(),
                if met { "met" } else { "MISSED" }
            );
        }
    }
    println!(
        "wrote {} in {:.2} s",
        out.join("report.md").display(),
        started.elapsed().as_secs_f64()
    );
}
