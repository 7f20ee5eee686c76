//! `aadc model`: the arm model's torque, link CoMs and whole-vehicle CoM at one pose, as JSON.

use crate::config::Config;
use crate::model::ArmModel;
use anyhow::{Context, bail};
use std::path::PathBuf;

/// Arguments of `aadc model`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Joint angles q1..q4, rad, comma separated.
    #[arg(long, value_name = "Q1,Q2,Q3,Q4", allow_hyphen_values = true)]
    pub q: String,
    /// Payload held, kg.
    #[arg(
        long,
        value_name = "KG",
        default_value_t = 0.0,
        allow_hyphen_values = true
    )]
    pub load: f64,
    /// Configuration file (default: the built-in configuration).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Parses `Q1,Q2,Q3,Q4` into four finite angles.
fn parse_q(text: &str) -> anyhow::Result<[f64; 4]> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 4 {
        bail!(
            "--q: expected 4 comma-separated joint angles in rad, got {}: {text:?}",
            parts.len()
        );
    }
    let mut q = [0.0; 4];
    for (j, p) in parts.iter().enumerate() {
        let v: f64 = p
            .parse()
            .with_context(|| format!("--q: joint {} is not a number: {p:?}", j + 1))?;
        if !v.is_finite() {
            bail!("--q: joint {} must be finite, got {v}", j + 1);
        }
        q[j] = v;
    }
    Ok(q)
}

/// The JSON object `aadc model` prints.
pub fn model_json(model: &ArmModel, q: &[f64; 4], load_kg: f64, gravity: f64) -> serde_json::Value {
    serde_json::json!({
        "tau": model.torque(q, load_kg, &[0.0, 0.0, gravity]),
        "link_coms": model.link_coms(q),
        "com": model.vehicle_com(q, load_kg),
    })
}

/// Runs `aadc model`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let q = parse_q(&args.q)?;
    if !(args.load.is_finite() && args.load >= 0.0) {
        bail!("--load: expected a payload mass >= 0 kg, got {}", args.load);
    }
    let model = ArmModel::new(&config);
    let json = model_json(&model, &q, args.load, config.vehicle.gravity_m_s2);
    // serde_json prints a non-finite number as `null`: an absurd --load overflows the torque.
    let tau = model.torque(&q, args.load, &[0.0, 0.0, config.vehicle.gravity_m_s2]);
    let com = model.vehicle_com(&q, args.load);
    if tau.iter().chain(com.iter()).any(|v| !v.is_finite()) {
        bail!(
            "--load: a payload of {:e} kg makes the model's torque not finite (no payload is that heavy)",
            args.load
        );
    }
    println!("{json}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_four_angles_and_rejects_bad_ones() {
        assert_eq!(parse_q("0, -1.5,1,2e-1").unwrap(), [0.0, -1.5, 1.0, 0.2]);
        assert!(
            parse_q("0,1,2")
                .unwrap_err()
                .to_string()
                .contains("expected 4")
        );
        assert!(
            parse_q("0,1,x,2")
                .unwrap_err()
                .to_string()
                .contains("joint 3")
        );
        assert!(
            parse_q("0,1,NaN,2")
                .unwrap_err()
                .to_string()
                .contains("finite")
        );
    }
}
