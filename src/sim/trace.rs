//! One run's time series: what the plant truly did and what the daemon reported, sampled on the
//! virtual clock, and its `trace.csv` form.

use std::fmt::Write as _;

use sitl::rotors::{MAX_ROTORS, PerRotor};

/// One sample of a run. Times are scenario time (negative during the pre-roll).
#[derive(Debug, Clone, PartialEq)]
pub struct TraceRow {
    /// Scenario time, s.
    pub t_s: f64,
    /// True position, NED, m (the hover set point is the origin).
    pub position_m: [f64; 3],
    /// True attitude as Euler ZYX angles: roll, pitch, yaw, rad.
    pub attitude_rad: [f64; 3],
    /// True body rates p, q, r, rad/s.
    pub rates_rad_s: [f64; 3],
    /// True rotor speeds, rad/s, in the airframe's motor order: the first `motors` slots.
    pub motor_rad_s: PerRotor,
    /// The vehicle's rotor count.
    pub motors: usize,
    /// The propellers' roll and pitch torque on the body, N·m.
    pub control_torque_nm: [f64; 2],
    /// Joint angles the daemon commanded, rad.
    pub joint_desired_rad: [f64; 4],
    /// Joint angles the plant's servos reached, rad.
    pub joint_rad: [f64; 4],
    /// The daemon's estimate of the lumped (non-arm) torque, N·m (its `TAU_LUM`).
    pub lumped_estimate_nm: [f64; 3],
    /// The torque the daemon's commanded pose makes, N·m (its `TAU_CMD`).
    pub swing_torque_nm: [f64; 3],
    /// The scenario's true disturbance torque on the body, N·m.
    pub disturbance_nm: [f64; 3],
    /// The swing NLP's objective at its last solution; `None` before the first solve.
    pub objective: Option<f64>,
}

impl TraceRow {
    /// The vehicle's rotor speeds, rad/s.
    pub fn motor_speeds(&self) -> &[f64] {
        &self.motor_rad_s[..self.motors.min(MAX_ROTORS)]
    }

    /// Distance from the hover set point in the horizontal plane, m.
    pub fn horizontal_offset_m(&self) -> f64 {
        self.position_m[0].hypot(self.position_m[1])
    }

    /// Angle between the body's z axis and the vertical, rad (Euler ZYX: cos tilt = cos roll · cos pitch).
    pub fn tilt_rad(&self) -> f64 {
        let [roll, pitch, _] = self.attitude_rad;
        (roll.cos() * pitch.cos()).clamp(-1.0, 1.0).acos()
    }

    /// Norm of the propellers' roll/pitch torque, N·m.
    pub fn control_torque_norm_nm(&self) -> f64 {
        self.control_torque_nm[0].hypot(self.control_torque_nm[1])
    }
}

/// The header of `trace.csv` for a vehicle of `motors` rotors, in column order.
pub fn csv_header(motors: usize) -> String {
    let mut cols = sitl::truth::state_columns(motors);
    cols.extend(["ctrl_roll_nm".into(), "ctrl_pitch_nm".into()]);
    cols.extend((1..=4).map(|i| format!("joint{i}_desired_rad")));
    cols.extend((1..=4).map(|i| format!("joint{i}_rad")));
    for prefix in ["tau_lum_est", "tau_swing", "dist"] {
        cols.extend(["roll", "pitch", "yaw"].map(|a| format!("{prefix}_{a}_nm")));
    }
    cols.push("objective".into());
    cols.join(",")
}

/// `trace.csv`: the header and one line per row, one motor column per rotor of the run's
/// vehicle. Numbers are printed with Rust's shortest round-trip form, so the file is a pure
/// function of the rows (same run, same bytes).
pub fn to_csv(rows: &[TraceRow]) -> String {
    let mut out = String::with_capacity(rows.len() * 400);
    let motors = rows.first().map_or(0, |r| r.motors.min(MAX_ROTORS));
    out.push_str(&csv_header(motors));
    out.push('\n');
    for r in rows {
        let fields = std::iter::once(r.t_s)
            .chain(r.position_m)
            .chain(r.attitude_rad)
            .chain(r.rates_rad_s)
            .chain(r.motor_rad_s[..motors].iter().copied())
            .chain(r.control_torque_nm)
            .chain(r.joint_desired_rad)
            .chain(r.joint_rad)
            .chain(r.lumped_estimate_nm)
            .chain(r.swing_torque_nm)
            .chain(r.disturbance_nm);
        for v in fields {
            // Writing to a String cannot fail.
            let _ = write!(out, "{v},");
        }
        if let Some(f) = r.objective {
            let _ = write!(out, "{f}");
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A level, still row at time `t`, for tests to modify.
    pub(crate) fn still_row(t_s: f64) -> TraceRow {
        TraceRow {
            t_s,
            position_m: [0.0; 3],
            attitude_rad: [0.0; 3],
            rates_rad_s: [0.0; 3],
            motor_rad_s: [0.0; MAX_ROTORS],
            motors: 6,
            control_torque_nm: [0.0; 2],
            joint_desired_rad: [0.0; 4],
            joint_rad: [0.0; 4],
            lumped_estimate_nm: [0.0; 3],
            swing_torque_nm: [0.0; 3],
            disturbance_nm: [0.0; 3],
            objective: None,
        }
    }

    #[test]
    fn every_line_has_as_many_fields_as_the_header() {
        let mut a = still_row(-0.01);
        a.objective = Some(0.25);
        let csv = to_csv(&[a, still_row(0.0)]);
        let widths: Vec<usize> = csv.lines().map(|l| l.split(',').count()).collect();
        assert_eq!(widths.len(), 3);
        assert!(widths.iter().all(|&w| w == widths[0]), "{widths:?}");
        assert_eq!(widths[0], 1 + 3 + 3 + 3 + 6 + 2 + 4 + 4 + 9 + 1);
        assert!(csv.lines().nth(1).unwrap().ends_with(",0.25"));
        assert!(csv.lines().nth(2).unwrap().ends_with(','));
    }

    #[test]
    fn tilt_combines_roll_and_pitch() {
        let mut r = still_row(0.0);
        r.attitude_rad = [0.3, 0.0, 1.0];
        assert!((r.tilt_rad() - 0.3).abs() < 1e-12);
        r.attitude_rad = [0.3, 0.4, 0.0];
        let expected = (0.3f64.cos() * 0.4f64.cos()).acos();
        assert!((r.tilt_rad() - expected).abs() < 1e-12);
        assert!(r.tilt_rad() > 0.4);
    }
}
