//! Numbers that say why a swing run did or did not beat the control group: how much of the
//! propellers' torque is fast (the vehicle reacting to the arm's own motion rather than to the
//! disturbance), and how long a joint sat on its bound.

use super::trace::TraceRow;

/// The window that separates slow from fast, s: the disturbances of the built-in scenarios
/// change over seconds; the arm's reaction kicks come and go within a fraction of one.
const SLOW_WINDOW_S: f64 = 0.5;

/// RMS of the propellers' roll/pitch torque minus its centred moving average over
/// [`SLOW_WINDOW_S`], N·m: the part of the control effort faster than any disturbance here.
pub fn fast_control_torque_rms(rows: &[&TraceRow]) -> f64 {
    if rows.len() < 3 {
        return 0.0;
    }
    let dt = (rows[rows.len() - 1].t_s - rows[0].t_s) / (rows.len() - 1) as f64;
    let half = ((0.5 * SLOW_WINDOW_S / dt).round() as usize).max(1);
    let mut sum = 0.0;
    for (i, r) in rows.iter().enumerate() {
        let (lo, hi) = (i.saturating_sub(half), (i + half).min(rows.len() - 1));
        let n = (hi - lo + 1) as f64;
        let mean = |a: usize| {
            rows[lo..=hi]
                .iter()
                .map(|w| w.control_torque_nm[a])
                .sum::<f64>()
                / n
        };
        let fast = [
            r.control_torque_nm[0] - mean(0),
            r.control_torque_nm[1] - mean(1),
        ];
        sum += fast[0] * fast[0] + fast[1] * fast[1];
    }
    (sum / rows.len() as f64).sqrt()
}

/// Seconds during which some joint was within `margin` of a bound, per joint.
pub fn time_at_bound(rows: &[&TraceRow], lo: &[f64; 4], hi: &[f64; 4], margin: f64) -> [f64; 4] {
    let mut t = [0.0; 4];
    for w in rows.windows(2) {
        let dt = w[1].t_s - w[0].t_s;
        for j in 0..4 {
            let q = w[0].joint_rad[j];
            if q <= lo[j] + margin || q >= hi[j] - margin {
                t[j] += dt;
            }
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::super::trace::tests::still_row;
    use super::*;

    #[test]
    fn a_slow_torque_is_not_fast_and_a_square_wave_at_10_hz_is() {
        let make = |f: &dyn Fn(f64) -> f64| -> Vec<TraceRow> {
            (0..1000)
                .map(|k| {
                    let t = 0.01 * f64::from(k);
                    let mut r = still_row(t);
                    r.control_torque_nm = [0.0, f(t)];
                    r
                })
                .collect()
        };
        let slow = make(&|t| 1.0 + 0.1 * t);
        let refs: Vec<&TraceRow> = slow.iter().collect();
        // Only the truncated windows at the ends see a little of the ramp.
        assert!(
            fast_control_torque_rms(&refs) < 5e-3,
            "{}",
            fast_control_torque_rms(&refs)
        );
        let square = make(&|t| {
            if (t * 20.0).floor() as i64 % 2 == 0 {
                1.0
            } else {
                -1.0
            }
        });
        let refs: Vec<&TraceRow> = square.iter().collect();
        let fast = fast_control_torque_rms(&refs);
        assert!((fast - 1.0).abs() < 0.1, "{fast}");
    }

    #[test]
    fn time_on_a_bound_is_counted_per_joint() {
        let rows: Vec<TraceRow> = (0..=10)
            .map(|k| {
                let mut r = still_row(0.1 * f64::from(k));
                r.joint_rad = [
                    if k < 4 {
                        0.005 - std::f64::consts::PI
                    } else {
                        0.0
                    },
                    0.0,
                    1.53,
                    0.0,
                ];
                r
            })
            .collect();
        let refs: Vec<&TraceRow> = rows.iter().collect();
        let lo = [-std::f64::consts::PI, -2.05, -2.0, -1.8];
        let hi = [std::f64::consts::PI, 2.05, 1.53, 2.0];
        let t = time_at_bound(&refs, &lo, &hi, 0.01);
        assert!(
            (t[0] - 0.4).abs() < 1e-9 && t[1] == 0.0 && (t[2] - 1.0).abs() < 1e-9,
            "{t:?}"
        );
    }
}
