//! Rows of the true state, as the `--truth-out` CSV of interfaces.md.

use std::fmt::Write as _;

/// The CSV header, exactly as interfaces.md writes it.
pub const TRUTH_HEADER: &str = "t_s,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad,p_rad_s,q_rad_s,r_rad_s,\
motor1_rad_s,motor2_rad_s,motor3_rad_s,motor4_rad_s,motor5_rad_s,motor6_rad_s,\
joint1_rad,joint2_rad,joint3_rad,joint4_rad,dist_roll_nm,dist_pitch_nm,dist_yaw_nm";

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
    /// Actual rotor speeds, rad/s.
    pub motors: [f64; 6],
    pub joints: [f64; 4],
    /// Scenario disturbance torque, N·m (body).
    pub disturbance: [f64; 3],
}

impl TruthRow {
    pub fn write_csv_line(&self, out: &mut String) {
        let _ = write!(out, "{:.6}", self.t_s);
        let fields = self
            .position
            .iter()
            .chain(&self.euler)
            .chain(&self.rate)
            .chain(&self.motors)
            .chain(&self.joints)
            .chain(&self.disturbance);
        for v in fields {
            let _ = write!(out, ",{v:.9e}");
        }
        out.push('\n');
    }
}

/// The whole CSV file for `rows`.
pub fn to_csv(rows: &[TruthRow]) -> String {
    let mut out = String::with_capacity(64 + rows.len() * 320);
    out.push_str(TRUTH_HEADER);
    out.push('\n');
    for r in rows {
        r.write_csv_line(&mut out);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_rows_have_the_same_columns() {
        assert_eq!(TRUTH_HEADER.split(',').count(), 23);
        let csv = to_csv(&[TruthRow {
            t_s: -20.0,
            ..TruthRow::default()
        }]);
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some(TRUTH_HEADER));
        let row: Vec<f64> = lines
            .next()
            .unwrap()
            .split(',')
            .map(|x| x.parse().unwrap())
            .collect();
        assert_eq!(row.len(), 23);
        assert_eq!(row[0], -20.0);
    }
}
