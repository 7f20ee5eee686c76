//! How much of the observer's disturbance the swing should cancel, judged from what the arm's
//! torque has done.
//!
//! The swing's target is `−a·d̂` (d̂ the observer's lumped disturbance). With the arm's torque
//! lagging the disturbance by a phase φ, cancelling all of it (`a = 1`) leaves a residual of
//! `2 − 2 cos φ` of the disturbance's power, worse than no swing beyond 60°; the best single
//! scale is `a = cos φ` (residual `sin² φ`). The lag is the observer's (about `2/w` for its
//! double pole at `w`) plus the arm's rise time; it is small for the slow torques the arm
//! follows and large for turbulence above the arm's bandwidth. The daemon cannot fly the
//! no-swing counterfactual, but it knows the arm's model torque at the *measured* joints,
//! `τ_arm`, and the net non-propeller torque the vehicle feels is `d + τ_arm`.
//!
//! [`Authority`] judges, per roll/pitch axis, how well the arm's torque has matched the
//! disturbance over an exponentially weighted window: the correlation
//! `ρ = −⟨d, τ⟩ / √(⟨d, d⟩ ⟨τ, τ⟩)`, which is `cos φ` for a torque the arm follows with a lag
//! φ. For an arm whose torque per unit authority carries the disturbance's power, the scale
//! `b` minimising `⟨(d + b·u)²⟩ = ⟨d²⟩ (1 − 2 b ρ + b²)` is `ρ` itself. The correlation does not
//! depend on the torque's scale, so it judges the lag whatever authority the arm had while
//! the window filled (a least-squares gain against the arm's own torque would mix the past
//! authority into the estimate and, with the authority falling, run away to zero). It compares
//! d̂ with the arm's torque passed through the observer's own disturbance response
//! (`w² / (s + w)²`, two first-order lags at the observer's bandwidth): d̂ is the true
//! disturbance through that filter, so both carry the same lag and their phase difference is
//! the arm's true one, the observer's included. The authority moves towards `ρ`, clamped to
//! `[min, 1]`, at a bounded rate. Only a disturbance whose windowed RMS reaches the floor is
//! judged (below it the authority stays: nothing to win or lose); an arm making almost
//! nothing against a disturbance above the floor (the authority near zero) cannot be judged
//! either, and its authority then grows back at the same rate, so that the next window can.

use nalgebra::{Vector2, Vector3};

/// The estimator's settings (`daemon.authority_*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AuthorityLimits {
    /// The weighting window's time constant, s.
    pub window_s: f64,
    /// How fast the authority may change, 1/s.
    pub rate_per_s: f64,
    /// The windowed RMS disturbance (per axis) below which the authority is not judged, N·m.
    pub floor_nm: f64,
    /// The least authority (1: the swing always cancels all of d̂).
    pub min: f64,
    /// Both signals are judged through two first-order lags at this bandwidth, rad/s: the
    /// band of torques that move the vehicle's position (0: every frequency alike).
    pub band_rad_s: f64,
}

/// An arm making less than this fraction of the floor (windowed RMS) is not judged.
const ARM_FLOOR_FRACTION: f64 = 0.2;

/// Per-axis (roll, pitch) authority of the swing over the observer's disturbance.
#[derive(Debug, Clone, PartialEq)]
pub struct Authority {
    a: Vector2<f64>,
    /// The arm's torque through the observer's disturbance response.
    observed_u: TwoLag,
    /// The band's lags on the disturbance and on the observed arm torque.
    band_d: TwoLag,
    band_u: TwoLag,
    /// Exponentially weighted moments: ⟨d̂ ũ⟩, ⟨ũ ũ⟩, ⟨d̂ d̂⟩.
    du: Vector2<f64>,
    uu: Vector2<f64>,
    dd: Vector2<f64>,
    started: bool,
}

impl Default for Authority {
    fn default() -> Self {
        Self {
            a: Vector2::new(1.0, 1.0),
            observed_u: TwoLag::default(),
            band_d: TwoLag::default(),
            band_u: TwoLag::default(),
            du: Vector2::zeros(),
            uu: Vector2::zeros(),
            dd: Vector2::zeros(),
            started: false,
        }
    }
}

/// Two first-order lags in series per axis, `w² / (s + w)²` in discrete time: each stage
/// moves the fraction `gain` (`1 − e^(−w·dt)` for a bandwidth `w`) of the way to its input.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct TwoLag {
    first: Vector2<f64>,
    second: Vector2<f64>,
}

impl TwoLag {
    /// At rest at `x` (its input has been `x` for long).
    fn at(x: Vector2<f64>) -> Self {
        Self {
            first: x,
            second: x,
        }
    }

    /// Steps axis `i` towards the input `x`; returns the output.
    fn step(&mut self, i: usize, x: f64, gain: f64) -> f64 {
        self.first[i] += gain * (x - self.first[i]);
        self.second[i] += gain * (self.first[i] - self.second[i]);
        self.second[i]
    }
}

impl Authority {
    /// The authority now, roll and pitch, each in `[min, 1]`.
    pub fn authority(&self) -> Vector2<f64> {
        self.a
    }

    /// The swing's target torque for the disturbance `d_hat_nm`: `−a·d̂` in roll and pitch,
    /// `−d̂` in yaw (the arm makes no yaw torque to judge).
    pub fn target(&self, d_hat_nm: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(-self.a.x * d_hat_nm.x, -self.a.y * d_hat_nm.y, -d_hat_nm.z)
    }

    /// Starts afresh at full authority (the swing begins or resumes).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// One cycle of `dt_s`: the observer's disturbance `d_hat_nm`, the arm's model torque at
    /// the measured joints `tau_arm_nm`, the observer's roll/pitch bandwidths `w_rad_s`.
    pub fn update(
        &mut self,
        d_hat_nm: &Vector3<f64>,
        tau_arm_nm: &Vector3<f64>,
        w_rad_s: [f64; 2],
        limits: &AuthorityLimits,
        dt_s: f64,
    ) {
        let finite = d_hat_nm
            .iter()
            .chain(tau_arm_nm.iter())
            .all(|v| v.is_finite());
        if !finite || !dt_s.is_finite() || dt_s <= 0.0 {
            return;
        }
        let d = d_hat_nm.xy();
        let tau = tau_arm_nm.xy();
        if !self.started {
            // The observer's response has been at the arm's torque for long.
            self.observed_u = TwoLag::at(tau);
            self.band_d = TwoLag::at(d);
            self.band_u = TwoLag::at(tau);
            self.started = true;
        }
        let k = 1.0 - (-dt_s / limits.window_s.max(dt_s)).exp();
        let step = limits.rate_per_s * dt_s;
        let min = limits.min.clamp(0.0, 1.0);
        let band = if limits.band_rad_s > 0.0 {
            1.0 - (-limits.band_rad_s * dt_s).exp()
        } else {
            1.0
        };
        for i in 0..2 {
            let g = 1.0 - (-w_rad_s[i].max(0.0) * dt_s).exp();
            let observed = self.observed_u.step(i, tau[i], g);
            let u = self.band_u.step(i, observed, band);
            let d = self.band_d.step(i, d[i], band);
            self.du[i] += k * (d * u - self.du[i]);
            self.uu[i] += k * (u * u - self.uu[i]);
            self.dd[i] += k * (d * d - self.dd[i]);
            if self.dd[i] < limits.floor_nm * limits.floor_nm {
                continue;
            }
            let arm_floor = ARM_FLOOR_FRACTION * limits.floor_nm;
            let wanted = if self.uu[i] < arm_floor * arm_floor {
                1.0
            } else {
                (-self.du[i] / (self.dd[i] * self.uu[i]).sqrt()).clamp(min, 1.0)
            };
            self.a[i] += (wanted - self.a[i]).clamp(-step, step);
            self.a[i] = self.a[i].clamp(min, 1.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const LIMITS: AuthorityLimits = AuthorityLimits {
        window_s: 2.0,
        rate_per_s: 0.5,
        floor_nm: 0.05,
        min: 0.0,
        band_rad_s: 0.0,
    };
    const W: f64 = 8.0;
    const DT: f64 = 0.01;

    /// The observer's disturbance response: two first-order lags at `W`.
    #[derive(Default)]
    struct Observer(TwoLag);
    impl Observer {
        fn step(&mut self, x: f64) -> f64 {
            self.0.step(0, x, 1.0 - (-W * DT).exp())
        }
    }

    /// Flies a roll disturbance `d(t)` against an arm that makes `−a·d̂` `arm_delay_s` late;
    /// returns the authority over time and the residual power `⟨(d + τ_arm)²⟩ / ⟨d²⟩` of the
    /// last `judged_s` seconds.
    fn fly(d: impl Fn(f64) -> f64, arm_delay_s: f64, secs: f64, judged_s: f64) -> (Vec<f64>, f64) {
        fly_with(&LIMITS, d, arm_delay_s, secs, judged_s)
    }

    fn fly_with(
        limits: &AuthorityLimits,
        d: impl Fn(f64) -> f64,
        arm_delay_s: f64,
        secs: f64,
        judged_s: f64,
    ) -> (Vec<f64>, f64) {
        let mut auth = Authority::default();
        let mut obs = Observer::default();
        let delay = (arm_delay_s / DT).round() as usize;
        let mut targets = vec![0.0; delay + 1];
        let (mut res, mut pow) = (0.0, 0.0);
        let mut a_hist = Vec::new();
        let n = (secs / DT) as usize;
        for i in 0..n {
            let t = i as f64 * DT;
            let d_true = d(t);
            let d_hat = obs.step(d_true);
            let tau_arm = targets[0];
            if t >= secs - judged_s {
                res += (d_true + tau_arm).powi(2);
                pow += d_true * d_true;
            }
            let d_hat_v = Vector3::new(d_hat, 0.0, 0.0);
            auth.update(
                &d_hat_v,
                &Vector3::new(tau_arm, 0.0, 0.0),
                [W, W],
                limits,
                DT,
            );
            targets.remove(0);
            targets.push(auth.target(&d_hat_v).x);
            a_hist.push(auth.authority().x);
        }
        (a_hist, res / pow)
    }

    #[test]
    fn a_slow_disturbance_keeps_full_authority() {
        // A 20 s sine: the observer's and the arm's 0.4 s are 7° of it.
        let (a, residual) = fly(|t| 0.4 * (2.0 * PI * t / 20.0).sin(), 0.15, 60.0, 30.0);
        let least = a[1000..].iter().copied().fold(1.0, f64::min);
        assert!(least > 0.95, "authority fell to {least}");
        assert!(residual < 0.05, "residual {residual}");
    }

    #[test]
    fn a_disturbance_the_arm_lags_by_a_quarter_period_loses_its_authority() {
        // 0.6 Hz: the observer's 2/w = 0.25 s and the arm's 0.15 s are 86° of it. Full
        // authority would leave about 1.9× the disturbance's power.
        let d = |t: f64| 0.3 * (2.0 * PI * 0.6 * t).sin();
        let (a, residual) = fly(d, 0.15, 40.0, 20.0);
        let last = *a.last().unwrap();
        assert!(last < 0.25, "authority {last}");
        assert!(residual < 1.1, "residual {residual}");
        // Full authority throughout, for comparison: much worse than nothing.
        let full = AuthorityLimits { min: 1.0, ..LIMITS };
        let (a_full, residual_full) = fly_with(&full, d, 0.15, 40.0, 20.0);
        assert!(a_full.iter().all(|&v| v == 1.0));
        assert!(
            residual_full > 1.3,
            "residual at full authority {residual_full}"
        );
    }

    #[test]
    fn the_authority_settles_near_the_cosine_of_the_lag() {
        // 0.3 Hz, 0.25 s + 0.15 s ≈ 0.4 s of lag: about 43°, cos 0.73 (the lags are not pure
        // delays, so the phase is somewhat less).
        let f = 0.3;
        let d = |t: f64| 0.3 * (2.0 * PI * f * t).sin();
        let (a, residual) = fly(d, 0.15, 60.0, 20.0);
        let settled = a[4000..].iter().sum::<f64>() / (a.len() - 4000) as f64;
        assert!((0.65..0.85).contains(&settled), "authority {settled}");
        // No worse than full authority (the residual is flat near its best scale).
        let full = AuthorityLimits { min: 1.0, ..LIMITS };
        let (_, residual_full) = fly_with(&full, d, 0.15, 60.0, 20.0);
        assert!(
            residual < residual_full,
            "residual {residual}, full {residual_full}"
        );
    }

    #[test]
    fn below_the_floor_the_authority_is_not_judged() {
        let d = |t: f64| 0.02 * (2.0 * PI * 0.8 * t).sin();
        let (a, _) = fly(d, 0.15, 30.0, 10.0);
        assert!(a.iter().all(|&v| v == 1.0));
    }

    #[test]
    fn authority_changes_at_most_at_its_rate_and_stays_in_range() {
        let d = |t: f64| 0.3 * (2.0 * PI * 0.8 * t).sin() + 0.2 * (2.0 * PI * 0.05 * t).cos();
        let (a, _) = fly(d, 0.2, 40.0, 10.0);
        let mut last = 1.0;
        for &v in &a {
            assert!((0.0..=1.0).contains(&v));
            assert!((v - last).abs() <= LIMITS.rate_per_s * DT + 1e-12);
            last = v;
        }
    }

    #[test]
    fn bad_input_leaves_the_authority_alone() {
        let mut auth = Authority::default();
        let nan = Vector3::new(f64::NAN, 0.0, 0.0);
        auth.update(&nan, &Vector3::zeros(), [W, W], &LIMITS, DT);
        auth.update(&Vector3::zeros(), &Vector3::zeros(), [W, W], &LIMITS, -1.0);
        assert_eq!(auth, Authority::default());
        assert_eq!(
            auth.target(&Vector3::new(0.1, -0.2, 0.3)),
            Vector3::new(-0.1, 0.2, -0.3)
        );
    }
}
