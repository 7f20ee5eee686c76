//! Hover calibration: what a settled hover says about the daemon's model.
//!
//! In a steady hover the rotors' total thrust holds the vehicle's weight, and with the swing
//! off and no outside disturbance the lumped torque the observer estimates is the model's own
//! error. So a settled hover measures two things no one knows well on the bench:
//! - the thrust-constant scale: the configured weight over the thrust the motor outputs make
//!   through the configured rotor model (tilt-corrected). A wrong `k_f` scales the propeller
//!   torque the observer is given, so its estimate of the disturbance is off by the same
//!   factor of what the propellers do (`AADC_KF_SCALE` corrects it);
//! - the static torque offset: what is left of the lumped estimate once the scale is right,
//!   the whole vehicle's centre-of-mass error (arm link masses, a battery off centre) as a
//!   roll/pitch torque (`AADC_TAU_OFS_R`/`_P` add it to the arm's model torque, so the swing
//!   does not chase it).
//!
//! Settled means: the swing is not running, the body rates are small and the observer follows
//! the rates closely (its residual is small), continuously for [`SETTLE_S`] before averaging
//! starts and [`WINDOW_S`] of averaging. Rates and residual are judged low-passed
//! ([`FILTER_S`]): a gyro's white noise alone would break any per-sample test. The estimate is offered, never applied: the operator
//! sets the parameters (telemetry and a STATUSTEXT say what to set).

use nalgebra::Vector3;

/// Body rates below this (each axis, rad/s) count as a still hover.
pub const MAX_RATE_RAD_S: f64 = 0.05;
/// The observer's rate residual below this (each axis, rad/s): its disturbance estimate has
/// converged (a residual `e` means a disturbance error of about `2·w·e` rad/s²).
pub const MAX_RESIDUAL_RAD_S: f64 = 0.01;
/// Time constant of the low-pass the rates and the residual are judged through, s.
pub const FILTER_S: f64 = 0.5;
/// Settled this long before averaging starts: the observer's transients die out.
pub const SETTLE_S: f64 = 2.0;
/// Averaged over this long before an estimate is offered.
pub const WINDOW_S: f64 = 5.0;
/// The tilt-corrected thrust must make at least this fraction of the weight for a ratio to
/// mean anything (on the ground, or disarmed, it does not).
pub const MIN_THRUST_FRACTION: f64 = 0.3;

/// One observer sample as the calibration sees it, with the corrections in force applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoverSample {
    pub t_s: f64,
    pub rates_rad_s: Vector3<f64>,
    /// Measured rates minus the observer's.
    pub residual_rad_s: Vector3<f64>,
    /// The observer's lumped-torque estimate.
    pub tau_lum_nm: Vector3<f64>,
    /// The propeller torque and total thrust the observer is given (scaled by the scale in
    /// force).
    pub tau_prop_nm: Vector3<f64>,
    pub thrust_n: f64,
    /// The cosine of the tilt (body z against gravity).
    pub cos_tilt: f64,
    /// The weight the configuration gives (vehicle, arm, the payload the model counts), N.
    pub weight_n: f64,
    /// Whether the swing may be moving the arm (active): then the hover is not calibrating.
    pub swinging: bool,
}

/// A calibration result, in the terms of the parameters that apply it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoverEstimate {
    /// The value to set `AADC_KF_SCALE` to.
    pub kf_scale: f64,
    /// The values to set `AADC_TAU_OFS_R`, `AADC_TAU_OFS_P` to, N·m.
    pub tau_offset_nm: [f64; 2],
    /// The seconds averaged.
    pub window_s: f64,
}

/// The thrust-constant scale a hover gives: weight over the tilt-corrected thrust the model
/// makes of the motor outputs, times the scale in force. `None` if the thrust is too small to
/// be a hover.
pub fn thrust_scale(weight_n: f64, thrust_n: f64, cos_tilt: f64, scale_now: f64) -> Option<f64> {
    flying(weight_n, thrust_n, cos_tilt).then(|| scale_now * weight_n / (thrust_n * cos_tilt))
}

/// The thrust holds the vehicle up: its tilt-corrected part makes at least
/// [`MIN_THRUST_FRACTION`] of `weight_n` (on the ground, or disarmed, it does not).
pub fn flying(weight_n: f64, thrust_n: f64, cos_tilt: f64) -> bool {
    weight_n > 0.0 && thrust_n * cos_tilt >= MIN_THRUST_FRACTION * weight_n
}

/// Sums over the window being averaged.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    n: u32,
    weight_n: f64,
    vertical_thrust_n: f64,
    tau_lum_nm: Vector3<f64>,
    tau_prop_nm: Vector3<f64>,
}

/// The running calibration.
#[derive(Debug, Clone, Default)]
pub struct HoverCalibration {
    /// When the present settled spell started.
    settled_since_s: Option<f64>,
    /// When averaging started in it.
    window_from_s: Option<f64>,
    sums: Sums,
    /// An estimate has been offered in the present spell.
    offered: bool,
    /// Low-passed rates and residual, and the last sample's time.
    filtered: Option<(Vector3<f64>, Vector3<f64>, f64)>,
    latest: Option<HoverEstimate>,
}

impl HoverCalibration {
    /// Takes one sample; `kf_scale_now` and `tau_offset_now` are the corrections in force.
    /// Returns true when a new estimate has become ready (once per settled spell).
    pub fn update(&mut self, s: &HoverSample, kf_scale_now: f64, tau_offset_now: [f64; 2]) -> bool {
        let (rates, residual) = self.low_pass(s);
        let settled = !s.swinging
            && all_below(&rates, MAX_RATE_RAD_S)
            && all_below(&residual, MAX_RESIDUAL_RAD_S)
            && thrust_scale(s.weight_n, s.thrust_n, s.cos_tilt, 1.0).is_some();
        if !settled {
            self.settled_since_s = None;
            self.window_from_s = None;
            self.sums = Sums::default();
            self.offered = false;
            return false;
        }
        let since = *self.settled_since_s.get_or_insert(s.t_s);
        if s.t_s - since < SETTLE_S {
            return false;
        }
        let from = *self.window_from_s.get_or_insert(s.t_s);
        let sums = &mut self.sums;
        sums.n += 1;
        sums.weight_n += s.weight_n;
        sums.vertical_thrust_n += s.thrust_n * s.cos_tilt;
        sums.tau_lum_nm += s.tau_lum_nm;
        sums.tau_prop_nm += s.tau_prop_nm;
        let window_s = s.t_s - from;
        if window_s < WINDOW_S {
            return false;
        }
        let n = f64::from(sums.n);
        let Some(kf_scale) = thrust_scale(
            sums.weight_n / n,
            sums.vertical_thrust_n / n,
            1.0,
            kf_scale_now,
        ) else {
            return false;
        };
        // The lumped estimate once the propeller torque is rescaled: what the propellers do
        // beyond the model at the scale in force comes out of the lumped part.
        let lum = sums.tau_lum_nm / n - (kf_scale / kf_scale_now - 1.0) * sums.tau_prop_nm / n;
        self.latest = Some(HoverEstimate {
            kf_scale,
            tau_offset_nm: [tau_offset_now[0] + lum.x, tau_offset_now[1] + lum.y],
            window_s,
        });
        !std::mem::replace(&mut self.offered, true)
    }

    /// The rates and residual through the low-pass, which starts at the first sample (and
    /// again after a gap).
    fn low_pass(&mut self, s: &HoverSample) -> (Vector3<f64>, Vector3<f64>) {
        let (rates, residual) = match self.filtered {
            Some((r, e, t)) if s.t_s > t && s.t_s - t < FILTER_S => {
                let a = (s.t_s - t) / FILTER_S;
                (r + (s.rates_rad_s - r) * a, e + (s.residual_rad_s - e) * a)
            }
            _ => (s.rates_rad_s, s.residual_rad_s),
        };
        self.filtered = Some((rates, residual, s.t_s));
        (rates, residual)
    }

    /// The latest estimate, from this settled spell or an earlier one.
    pub fn latest(&self) -> Option<HoverEstimate> {
        self.latest
    }
}

fn all_below(v: &Vector3<f64>, limit: f64) -> bool {
    v.iter().all(|x| x.abs() < limit)
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: f64 = 36.8;

    /// A hover whose true thrust per model thrust is `true_scale` and whose vehicle carries
    /// `offset` N·m of static torque the arm model does not know: the observer, fed the model
    /// propeller torque `τ_model = τ_true / true_scale · kf_now`, settles at
    /// `τ̂_lum = -(τ_model + τ_arm)` with `τ_true = -(τ_arm + offset)`.
    fn hover(t_s: f64, true_scale: f64, offset: [f64; 2], kf_now: f64) -> HoverSample {
        let tau_arm = Vector3::new(0.05, -1.5, 0.0);
        let tau_true = -(tau_arm + Vector3::new(offset[0], offset[1], 0.0));
        let tau_model = tau_true * kf_now / true_scale;
        let cos_tilt = (5.9f64).to_radians().cos();
        HoverSample {
            t_s,
            rates_rad_s: Vector3::new(0.001, -0.002, 0.0),
            residual_rad_s: Vector3::new(0.0005, 0.0, -0.0003),
            tau_lum_nm: -(tau_model + tau_arm),
            tau_prop_nm: tau_model,
            thrust_n: W / cos_tilt * kf_now / true_scale,
            cos_tilt,
            weight_n: W,
            swinging: false,
        }
    }

    fn run(
        c: &mut HoverCalibration,
        from_s: f64,
        to_s: f64,
        f: impl Fn(f64) -> HoverSample,
    ) -> bool {
        let mut ready = false;
        let mut t = from_s;
        while t <= to_s {
            ready |= c.update(&f(t), 1.0, [0.0, 0.0]);
            t += 0.01;
        }
        ready
    }

    #[test]
    fn a_settled_hover_recovers_the_thrust_scale_and_the_offset() {
        let mut c = HoverCalibration::default();
        assert!(!run(&mut c, 0.0, SETTLE_S + WINDOW_S - 0.1, |t| hover(
            t,
            1.1,
            [0.03, -0.08],
            1.0
        )));
        assert_eq!(
            c.latest(),
            None,
            "not yet {} s settled",
            SETTLE_S + WINDOW_S
        );
        assert!(run(&mut c, SETTLE_S + WINDOW_S, 9.0, |t| hover(
            t,
            1.1,
            [0.03, -0.08],
            1.0
        )));
        let e = c.latest().unwrap();
        assert!((e.kf_scale - 1.1).abs() < 1e-9, "{e:?}");
        assert!((e.tau_offset_nm[0] - 0.03).abs() < 1e-9, "{e:?}");
        assert!((e.tau_offset_nm[1] + 0.08).abs() < 1e-9, "{e:?}");
    }

    #[test]
    fn with_the_estimate_applied_a_second_calibration_agrees() {
        // The observer now sees the rescaled propeller torque and the offset as arm torque.
        let mut c = HoverCalibration::default();
        let (kf, ofs) = (1.1, [0.03, -0.08]);
        let sample = |t| {
            let mut s = hover(t, 1.1, ofs, kf);
            // τ̂_lum = -(τ_prop + τ_arm + offset) = 0: the model is right now.
            s.tau_lum_nm = Vector3::zeros();
            s
        };
        let mut t = 0.0;
        while t < 8.0 {
            c.update(&sample(t), kf, ofs);
            t += 0.01;
        }
        let e = c.latest().unwrap();
        assert!((e.kf_scale - 1.1).abs() < 1e-9, "{e:?}");
        assert_eq!(e.tau_offset_nm, ofs);
    }

    #[test]
    fn motion_swinging_or_a_lagging_observer_restarts_the_spell() {
        for spoil in 0..3 {
            let mut c = HoverCalibration::default();
            let ready = run(&mut c, 0.0, 12.0, |t| {
                let mut s = hover(t, 1.1, [0.0, 0.0], 1.0);
                // Spoiled for 0.3 s every 4 s: never 7 s settled in a row.
                if (t % 4.0) < 0.3 {
                    match spoil {
                        0 => s.rates_rad_s.x = 0.2,
                        1 => s.swinging = true,
                        _ => s.residual_rad_s.y = 0.05,
                    }
                }
                s
            });
            assert!(!ready && c.latest().is_none(), "spoiled by {spoil}");
        }
    }

    /// White gyro noise of the SITL's size (σ 5.4 mrad/s per 250 Hz sample) on a still hover
    /// does not keep the hover from counting as settled.
    #[test]
    fn gyro_noise_alone_does_not_unsettle_a_hover() {
        let mut c = HoverCalibration::default();
        let mut x: u64 = 1;
        let mut noise = move || {
            // Sum of 12 uniforms - 6: near-normal with σ 1.
            (0..12)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    (x >> 11) as f64 / (1u64 << 53) as f64
                })
                .sum::<f64>()
                - 6.0
        };
        let mut ready = false;
        let mut t = 0.0;
        while t < 8.0 {
            let mut s = hover(t, 0.9, [0.0, 0.0], 1.0);
            let n = Vector3::new(noise(), noise(), noise()) * 0.0054;
            s.rates_rad_s += n;
            s.residual_rad_s += n;
            ready |= c.update(&s, 1.0, [0.0, 0.0]);
            t += 0.01;
        }
        assert!(ready);
        assert!((c.latest().unwrap().kf_scale - 0.9).abs() < 1e-9);
    }

    #[test]
    fn no_thrust_is_no_hover() {
        assert_eq!(thrust_scale(W, 0.0, 1.0, 1.0), None);
        assert_eq!(thrust_scale(W, 5.0, 1.0, 1.0), None);
        let tilted = thrust_scale(W, W / 1.1 / 0.9, 0.9, 2.0).unwrap();
        assert!((tilted - 2.2).abs() < 1e-12, "{tilted}");
    }
}
