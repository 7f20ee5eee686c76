//! A scenario in a few markdown lines, for `report.md`.

use std::fmt::Write as _;

use sitl::scenario::{Disturbance, Profile, Scenario};

pub fn describe(s: &Scenario) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Hover at the origin, yaw 0, holding {} kg; {} s settling pre-roll, then {} s measured.",
        s.load_kg, s.settle_s, s.duration_s
    );
    if let Some(t) = s.drop_load_at_s {
        let _ = writeln!(
            out,
            "The gripper opens at t = {t} s and the payload falls free."
        );
    }
    let torques: Vec<_> = s
        .disturbances
        .iter()
        .filter(|d| !d.axis.is_force())
        .collect();
    let forces: Vec<_> = s
        .disturbances
        .iter()
        .filter(|d| d.axis.is_force())
        .collect();
    if !torques.is_empty() {
        let _ = writeln!(out, "\nDisturbance torques on the body:\n");
        list_terms(&mut out, &torques);
    }
    if !forces.is_empty() {
        let [x, y, z] = s.force_at_m;
        let _ = writeln!(
            out,
            "\nDisturbance forces on the vehicle (world frame), at ({x}, {y}, {z}) m in the body frame:\n"
        );
        list_terms(&mut out, &forces);
    }
    out
}

fn list_terms(out: &mut String, terms: &[&Disturbance]) {
    for d in terms {
        let unit = d.axis.unit();
        let shape = match &d.profile {
            Profile::Sine { period_s } => format!(
                "{} sin(2π (t − {}) / {period_s}) {unit}",
                d.amplitude, d.start_s
            ),
            Profile::Step => format!("{} {unit}", d.amplitude),
            Profile::Turbulence(t) => format!(
                "turbulence of RMS {} {unit}, corner {} Hz (seed {})",
                d.amplitude, t.corner_hz, t.seed
            ),
        };
        let _ = writeln!(
            out,
            "- {}: {shape} for {} ≤ t ≤ {} s",
            d.axis.name(),
            d.start_s,
            d.end_s
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim2_lists_both_disturbances() {
        let text = describe(&Scenario::builtin("sim2").unwrap());
        assert!(
            text.contains("- roll: -0.6 sin(2π (t − 10) / 10) N·m for 10 ≤ t ≤ 25 s"),
            "{text}"
        );
        assert!(
            text.contains("- pitch: 1.2 sin(2π (t − 5) / 30) N·m for 5 ≤ t ≤ 20 s"),
            "{text}"
        );
        let sim1 = describe(&Scenario::builtin("sim1").unwrap());
        assert!(sim1.contains("opens at t = 10 s"), "{sim1}");
    }
}
