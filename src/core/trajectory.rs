//! Shapes the swing's joint goals into a speed- and acceleration-limited trajectory.
//!
//! The arm's inertial reaction on the body grows with joint acceleration, and the hover model
//! the observer is fed leaves it out: fast goal changes land in the estimated lumped torque,
//! flip the target and drive the arm faster still (a fast loop through the observer). Each
//! joint therefore follows the moving solver goal with bounded speed and acceleration,
//! braking so as to arrive without overshoot; that keeps the swing slow next to the observer's
//! and the autopilot's bandwidths (method.md: "rate-limit changes the swing makes").

/// Per-joint position and velocity of the commanded trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointShaper {
    q: [f64; 4],
    v: [f64; 4],
}

impl JointShaper {
    /// A trajectory at rest at `q`.
    pub fn at_rest(q: [f64; 4]) -> Self {
        Self { q, v: [0.0; 4] }
    }

    /// The commanded pose.
    pub fn pose(&self) -> [f64; 4] {
        self.q
    }

    /// The commanded joint velocities, rad/s.
    #[cfg(test)]
    pub fn velocity(&self) -> [f64; 4] {
        self.v
    }

    /// As [`JointShaper::step`], and never outside `[lo, hi]`: braking a fraction of a step
    /// late towards a goal on a joint's bound (or rounding) would pass the bound by a hair,
    /// and the independent pose check would refuse that command. A joint held at its bound
    /// stops there.
    pub fn step_within(
        &mut self,
        goal: &[f64; 4],
        (lo, hi): ([f64; 4], [f64; 4]),
        max_speed: [f64; 4],
        max_accel: [f64; 4],
        dt: f64,
    ) -> [f64; 4] {
        self.step(goal, max_speed, max_accel, dt);
        for j in 0..4 {
            let clamped = self.q[j].clamp(lo[j], hi[j]);
            if clamped != self.q[j] {
                self.q[j] = clamped;
                self.v[j] = 0.0;
            }
        }
        self.q
    }

    /// Advances by `dt` towards `goal`, each joint's speed at most `max_speed` and its
    /// acceleration at most `max_accel`; returns the new pose.
    pub fn step(
        &mut self,
        goal: &[f64; 4],
        max_speed: [f64; 4],
        max_accel: [f64; 4],
        dt: f64,
    ) -> [f64; 4] {
        for j in 0..4 {
            let (q, v, goal) = (&mut self.q[j], &mut self.v[j], goal[j]);
            let (max_speed, max_accel) = (max_speed[j], max_accel[j]);
            let dv_max = max_accel * dt;
            let e = goal - *q;
            // The fastest speed from which a discrete-time braking at `max_accel` still
            // stops at the goal, and never a step past it.
            let half = 0.5 * dv_max;
            let braking = (half * half + 2.0 * max_accel * e.abs()).sqrt() - half;
            let wanted = e.signum() * braking.min(max_speed).min(e.abs() / dt);
            *v = (*v + (wanted - *v).clamp(-dv_max, dv_max)).clamp(-max_speed, max_speed);
            *q += *v * dt;
        }
        self.q
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    /// Speed and acceleration (from the positions alone, by finite differences) stay within
    /// the limits on the way to a far goal, and the pose settles at the goal with at most a
    /// negligible overshoot.
    #[test]
    fn respects_limits_and_arrives_without_overshoot() {
        let (vmax, amax) = (1.0, 4.0);
        let goal = [1.0, -0.6, 0.05, 0.0];
        let mut s = JointShaper::at_rest([0.0; 4]);
        let mut path = vec![s.pose()];
        for _ in 0..400 {
            path.push(s.step(&goal, [vmax; 4], [amax; 4], DT));
        }
        for w in path.windows(3) {
            for ((a, b), c) in w[0].iter().zip(&w[1]).zip(&w[2]) {
                let (v1, v2) = ((b - a) / DT, (c - b) / DT);
                assert!(v2.abs() <= vmax + 1e-9, "speed {v2}");
                assert!(
                    ((v2 - v1) / DT).abs() <= amax + 1e-6,
                    "accel {}",
                    (v2 - v1) / DT
                );
            }
        }
        for j in 0..4 {
            let overshoot = path
                .iter()
                .map(|q| (q[j] - goal[j]) * goal[j].signum())
                .fold(f64::MIN, f64::max);
            // Speeds that are no whole multiple of one step's change brake a fraction of a
            // step late: at most one step of acceleration's travel, far below a servo tick.
            assert!(
                overshoot <= amax * DT * DT,
                "joint {j} overshoots by {overshoot}"
            );
            assert!((s.pose()[j] - goal[j]).abs() < 1e-6);
            assert!(s.velocity()[j].abs() < 1e-6);
        }
    }

    /// Heading for a goal on the bound, the pose never passes it, though the plain step
    /// does by a hair at some speeds.
    #[test]
    fn step_within_stays_inside_the_bounds() {
        let (vmax, amax) = (2.0, 1.5);
        let hi = [std::f64::consts::PI, 2.05, 1.53, 2.0];
        let lo = hi.map(|v| -v);
        let mut passed_plain = false;
        for start in [2.0, 2.5, 2.9, 3.0, 3.1] {
            let goal = [hi[0], 0.0, 0.0, 0.0];
            let mut within = JointShaper::at_rest([start, 0.0, 0.0, 0.0]);
            let mut plain = within;
            for _ in 0..500 {
                let q = within.step_within(&goal, (lo, hi), [vmax; 4], [amax; 4], DT);
                assert!(q[0] <= hi[0], "from {start}: {} past the bound", q[0]);
                passed_plain |= plain.step(&goal, [vmax; 4], [amax; 4], DT)[0] > hi[0];
            }
            assert!((within.pose()[0] - hi[0]).abs() < 1e-6);
        }
        assert!(
            passed_plain,
            "no start makes the plain step overshoot: the test shows nothing"
        );
    }

    /// A joint moving fast towards a goal that jumps behind it slows down at the limit
    /// rather than reversing at once.
    #[test]
    fn reversal_is_acceleration_limited() {
        let mut s = JointShaper::at_rest([0.0; 4]);
        for _ in 0..100 {
            s.step(&[2.0; 4], [1.0; 4], [4.0; 4], DT);
        }
        assert!((s.velocity()[0] - 1.0).abs() < 1e-12);
        s.step(&[-2.0; 4], [1.0; 4], [4.0; 4], DT);
        assert!((s.velocity()[0] - (1.0 - 4.0 * DT)).abs() < 1e-12);
    }
}
