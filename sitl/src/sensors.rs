//! Seeded sensor noise. The gyro is the only sensor the nominal controller
//! and the daemon differentiate through, so it is the one that matters.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::arm::V3;

/// Rate noise density, rad/s/√Hz: the RotorS / PX4-Gazebo IMU plugin's default (twice an
/// ADIS16448's figure, drawn as σ = density·√rate). In amplitude it is about twice a BMI088's
/// and ten times an ICM-42688-P's datasheet noise: a pessimistic electronic-noise floor
/// (README, "The gyro noise against real IMUs").
pub const GYRO_NOISE_DENSITY: f64 = 3.394e-4;

#[derive(Debug, Clone)]
pub struct Gyro {
    noise: Option<(Normal<f64>, ChaCha8Rng)>,
}

impl Gyro {
    /// White noise of `density` (rad/s/√Hz, e.g. [`GYRO_NOISE_DENSITY`]) sampled at
    /// `rate_hz`, or none.
    pub fn new(enabled: bool, density: f64, rate_hz: f64, seed: u64) -> Gyro {
        let sigma = density * rate_hz.max(0.0).sqrt();
        Gyro {
            noise: match Normal::new(0.0, sigma) {
                Ok(n) if enabled && sigma > 0.0 => Some((n, ChaCha8Rng::seed_from_u64(seed))),
                _ => None,
            },
        }
    }

    /// One reading of the true body rate.
    pub fn sample(&mut self, truth: &V3) -> V3 {
        match &mut self.noise {
            Some((n, rng)) => truth + V3::new(n.sample(rng), n.sample(rng), n.sample(rng)),
            None => *truth,
        }
    }

    pub fn sigma(&self) -> f64 {
        self.noise.as_ref().map_or(0.0, |(n, _)| n.std_dev())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_noise_has_the_configured_spread_and_repeats() {
        let mut a = Gyro::new(true, GYRO_NOISE_DENSITY, 250.0, 7);
        let mut b = Gyro::new(true, GYRO_NOISE_DENSITY, 250.0, 7);
        let n = 20000;
        let mut sum_sq = 0.0;
        for _ in 0..n {
            let s = a.sample(&V3::zeros());
            assert_eq!(s, b.sample(&V3::zeros()));
            sum_sq += s.norm_squared();
        }
        let rms = (sum_sq / (3.0 * n as f64)).sqrt();
        let sigma = GYRO_NOISE_DENSITY * 250f64.sqrt();
        assert!((rms / sigma - 1.0).abs() < 0.02, "{rms} vs {sigma}");
        let mut off = Gyro::new(false, GYRO_NOISE_DENSITY, 250.0, 7);
        assert_eq!(off.sample(&V3::new(1.0, 2.0, 3.0)), V3::new(1.0, 2.0, 3.0));
    }
}
