//! Rows of the true state, as the `--truth-out` CSV of interfaces.md: one motor column per
//! rotor of the simulated vehicle (`motor1_rad_s` … `motor6_rad_s` for the paper's hexarotor,
//! four for a quad, eight for an octorotor).

use std::fmt::Write as _;

use crate::rotors::PerRotor;

/// The leading columns of the truth file and of `aadc sim`'s trace: time, position, attitude,
/// body rates and one speed per rotor of a vehicle of `motors` rotors.
pub fn state_columns(motors: usize) -> Vec<String> {
    let mut cols: Vec<String> = [
        "t_s",
        "x_m",
        "y_m",
        "z_m",
        "roll_rad",
        "pitch_rad",
        "yaw_rad",
        "p_rad_s",
        "q_rad_s",
        "r_rad_s",
    ]
    .map(String::from)
    .to_vec();
    cols.extend((1..=motors).map(|i| format!("motor{i}_rad_s")));
    cols
}

/// The CSV header for a vehicle of `motors` rotors, in interfaces.md's column order.
pub fn header(motors: usize) -> String {
    let mut cols = state_columns(motors);
    cols.extend((1..=4).map(|i| format!("joint{i}_rad")));
    cols.extend(["dist_roll_nm", "dist_pitch_nm", "dist_yaw_nm"].map(String::from));
    cols.join(",")
}

/// The true state at one instant. `t_s` is scenario time (negative in the pre-roll).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TruthRow {
    pub t_s: f64,
    /// NED, m.
    pub position: [f64; 3],
    /// Roll, pitch, yaw (ZYX), rad.
    pub euler: [f64; 3],
    /// Body rates p, q, r, rad/s.
    pub rate: [f64; 3],
    /// Actual rotor speeds, rad/s (slots past the vehicle's rotors 0).
    pub motors: PerRotor,
    pub joints: [f64; 4],
    /// Scenario disturbance torque, N·m (body).
    pub disturbance: [f64; 3],
}

impl TruthRow {
    /// One CSV line with the first `motors` rotor speeds.
    pub fn write_csv_line(&self, motors: usize, out: &mut String) {
        let _ = write!(out, "{:.6}", self.t_s);
        let fields = self
            .position
            .iter()
            .chain(&self.euler)
            .chain(&self.rate)
            .chain(&self.motors[..motors.min(self.motors.len())])
            .chain(&self.joints)
            .chain(&self.disturbance);
        for v in fields {
            let _ = write!(out, ",{v:.9e}");
        }
        out.push('\n');
    }
}

/// The whole CSV file for `rows` of a vehicle of `motors` rotors.
pub fn to_csv(rows: &[TruthRow], motors: usize) -> String {
    let mut out = String::with_capacity(64 + rows.len() * 320);
    out.push_str(&header(motors));
    out.push('\n');
    for r in rows {
        r.write_csv_line(motors, &mut out);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_rows_have_the_same_columns() {
        // interfaces.md's header for the paper's hexarotor.
        assert_eq!(
            header(6),
            "t_s,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad,p_rad_s,q_rad_s,r_rad_s,\
motor1_rad_s,motor2_rad_s,motor3_rad_s,motor4_rad_s,motor5_rad_s,motor6_rad_s,\
joint1_rad,joint2_rad,joint3_rad,joint4_rad,dist_roll_nm,dist_pitch_nm,dist_yaw_nm"
        );
        for motors in [4, 6, 8] {
            let csv = to_csv(
                &[TruthRow {
                    t_s: -20.0,
                    motors: std::array::from_fn(|i| i as f64),
                    ..TruthRow::default()
                }],
                motors,
            );
            let mut lines = csv.lines();
            let head = lines.next().unwrap();
            assert_eq!(head.split(',').count(), 17 + motors);
            let row: Vec<f64> = lines
                .next()
                .unwrap()
                .split(',')
                .map(|x| x.parse().unwrap())
                .collect();
            assert_eq!(row.len(), 17 + motors);
            assert_eq!(row[0], -20.0);
            assert_eq!(row[10 + motors - 1], (motors - 1) as f64);
        }
    }
}
