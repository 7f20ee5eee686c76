//! The discrete filters the autopilots put on their signals, written as each project writes
//! them: ArduPilot's first-order low-pass (`calc_lowpass_alpha_dt`, alpha = dt / (dt + 1/(2π f))),
//! and PX4's second-order Butterworth biquad (`math::LowPassFilter2p`), designed for a fixed
//! sample rate.

use std::f64::consts::PI;

use crate::arm::V3;

/// First-order low-pass; a cutoff of 0 passes the input through (both projects' convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass {
    pub cutoff_hz: f64,
    pub value: V3,
}

impl LowPass {
    pub fn new(cutoff_hz: f64) -> LowPass {
        LowPass {
            cutoff_hz,
            value: V3::zeros(),
        }
    }

    /// The filter's gain for a step of `dt_s`.
    pub fn alpha(cutoff_hz: f64, dt_s: f64) -> f64 {
        if cutoff_hz <= 0.0 || dt_s <= 0.0 {
            return 1.0;
        }
        dt_s / (dt_s + 1.0 / (2.0 * PI * cutoff_hz))
    }

    pub fn apply(&mut self, sample: V3, dt_s: f64) -> V3 {
        self.value += (sample - self.value) * LowPass::alpha(self.cutoff_hz, dt_s);
        self.value
    }
}

/// Second-order Butterworth low-pass in direct form II, per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Butterworth2 {
    b: [f64; 3],
    a: [f64; 2],
    delay: [V3; 2],
    /// A cutoff of 0 or at/above Nyquist disables the filter (PX4's rule).
    enabled: bool,
}

impl Butterworth2 {
    pub fn new(sample_hz: f64, cutoff_hz: f64) -> Butterworth2 {
        let enabled = cutoff_hz > 0.0 && cutoff_hz < 0.5 * sample_hz;
        let (b, a) = if enabled {
            let ohm = (PI * cutoff_hz / sample_hz).tan();
            let c = 1.0 + 2.0 * (PI / 4.0).cos() * ohm + ohm * ohm;
            let b0 = ohm * ohm / c;
            (
                [b0, 2.0 * b0, b0],
                [
                    2.0 * (ohm * ohm - 1.0) / c,
                    (1.0 - 2.0 * (PI / 4.0).cos() * ohm + ohm * ohm) / c,
                ],
            )
        } else {
            ([1.0, 0.0, 0.0], [0.0, 0.0])
        };
        Butterworth2 {
            b,
            a,
            delay: [V3::zeros(); 2],
            enabled,
        }
    }

    /// Sets the state so that a constant `sample` passes unchanged.
    pub fn reset(&mut self, sample: V3) {
        let dc = sample / (self.b[0] + self.b[1] + self.b[2]);
        self.delay = [dc, dc];
    }

    pub fn apply(&mut self, sample: V3) -> V3 {
        if !self.enabled {
            return sample;
        }
        let d0 = sample - self.delay[0] * self.a[0] - self.delay[1] * self.a[1];
        let out = d0 * self.b[0] + self.delay[0] * self.b[1] + self.delay[1] * self.b[2];
        self.delay = [d0, self.delay[0]];
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn butterworth_passes_dc_and_halves_power_at_the_cutoff() {
        let (fs, fc) = (400.0, 40.0);
        let mut f = Butterworth2::new(fs, fc);
        f.reset(V3::new(1.0, -2.0, 0.5));
        let y = f.apply(V3::new(1.0, -2.0, 0.5));
        assert!((y - V3::new(1.0, -2.0, 0.5)).norm() < 1e-12);
        // A sine at the cutoff comes out at 1/√2 of its amplitude (-3 dB).
        let mut f = Butterworth2::new(fs, fc);
        let mut peak = 0.0f64;
        for k in 0..4000 {
            let x = (2.0 * PI * fc * k as f64 / fs).sin();
            let y = f.apply(V3::new(x, 0.0, 0.0)).x;
            if k > 2000 {
                peak = peak.max(y.abs());
            }
        }
        assert!((peak - 0.5f64.sqrt()).abs() < 0.01, "{peak}");
    }

    #[test]
    fn first_order_low_pass_has_its_time_constant() {
        let mut f = LowPass::new(1.0);
        let dt = 1e-4;
        let tau = 1.0 / (2.0 * PI);
        for _ in 0..(tau / dt).round() as usize {
            f.apply(V3::new(1.0, 0.0, 0.0), dt);
        }
        assert!((f.value.x - (1.0 - (-1.0f64).exp())).abs() < 1e-3);
        assert_eq!(LowPass::alpha(0.0, 0.01), 1.0);
    }
}
