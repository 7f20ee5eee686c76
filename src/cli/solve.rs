//! `aadc solve`: the swing NLP for JSON lines on standard input, one JSON answer per line.

use crate::config::Config;
use crate::solver::{SwingProblem, SwingSolver};
use serde::Deserialize;
use std::io::{BufRead, Write};
use std::path::PathBuf;

/// Arguments of `aadc solve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file (default: the built-in configuration).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// One input line.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Request {
    tau_target: [f64; 3],
    q_now: [f64; 4],
    #[serde(default)]
    load_kg: f64,
    gravity_body: Option<[f64; 3]>,
    w1: Option<[f64; 3]>,
    w2: Option<[f64; 4]>,
}

/// The answer to one line (a solution, or `{"error": ...}`).
fn answer(solver: &mut SwingSolver, config: &Config, line: &str) -> serde_json::Value {
    let request: Request = match serde_json::from_str(line) {
        Ok(r) => r,
        Err(e) => return serde_json::json!({ "error": format!("malformed request: {e}") }),
    };
    let mut problem = SwingProblem::new(
        &config.solver,
        request.tau_target,
        request.q_now,
        request.load_kg,
        config.vehicle.gravity_m_s2,
    );
    if let Some(g) = request.gravity_body {
        problem.gravity_body = g;
    }
    if let Some(w1) = request.w1 {
        problem.w1 = w1;
    }
    if let Some(w2) = request.w2 {
        problem.w2 = w2;
    }
    match solver.solve(&problem, None) {
        // Inputs each finite but absurd together (a payload of 1e308 kg) overflow the model's
        // torque: say so rather than print `null` where a number is promised.
        Ok(s) if !s.tau.iter().chain([&s.objective]).all(|v| v.is_finite()) => serde_json::json!({
            "error": "the model torque at the solution is not finite: load_kg or gravity_body is too large"
        }),
        Ok(s) => serde_json::json!({
            "q": s.q,
            "tau": s.tau,
            "objective": s.objective,
            "status": s.status.as_str(),
            "iterations": s.iterations,
            "solve_us": s.solve_time.as_secs_f64() * 1e6,
        }),
        Err(e) => serde_json::json!({ "error": e.to_string() }),
    }
}

/// Answers every line of `input` on `output`, flushing each answer; blank lines are skipped.
///
/// Lines are read as bytes, so a line that is not UTF-8 is one bad line (answered with an
/// error naming the byte) rather than the end of the stream.
pub fn serve(
    solver: &mut SwingSolver,
    config: &Config,
    mut input: impl BufRead,
    mut output: impl Write,
) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    loop {
        bytes.clear();
        if input.read_until(b'\n', &mut bytes)? == 0 {
            return Ok(());
        }
        let value = match std::str::from_utf8(&bytes) {
            Ok(line) if line.trim().is_empty() => continue,
            Ok(line) => answer(solver, config, line),
            Err(e) => serde_json::json!({
                "error": format!(
                    "malformed request: invalid UTF-8 at byte {} of the line",
                    e.valid_up_to()
                )
            }),
        };
        writeln!(output, "{value}")?;
        output.flush()?;
    }
}

/// Runs `aadc solve`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let mut solver = SwingSolver::new(&config)?;
    serve(
        &mut solver,
        &config,
        std::io::stdin().lock(),
        std::io::stdout().lock(),
    )
}
