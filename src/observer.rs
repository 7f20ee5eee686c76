//! The extended state observer (ESO) of method.md, eq 16, one second-order observer per body axis.
//!
//! Per axis the plant is `y' = b + d`, `d' = 0`, where `y = J ω + h` is the whole vehicle's
//! angular momentum, `b` the known torque (the propellers' torque minus the gyroscopic term
//! `ω × y`, plus the arm's *model* torque at the measured joints) and `d` the lumped, unknown
//! rest, N·m. Feeding the arm's model torque in as a known input (rather than subtracting it
//! from a total estimate afterwards) is what keeps the swing loop stable (method.md, "The
//! observer").
//!
//! `J` is the configured body inertia plus the arm's share with its joints locked, and `h` the
//! arm's own angular momentum from the measured joint velocities (both from the caller; zero
//! gives method.md's model exactly, `J ω' = τ + J d`). With them the arm's reaction torque on
//! the body, `−h'`, is a known part of the plant instead of a fast lumped disturbance the
//! swing would chase: the momentum is measured, its rate never differentiated.
//!
//! Discretisation: the plant is discretised exactly for the interval `h` between the *sample
//! timestamps* (zero-order hold on `b`), `A = [[1, h], [0, 1]]`, `B = [h, 0]ᵀ`, and the
//! observer is the current (predict, then correct with the new sample) form with gains
//! `L = [1 - z², (1 - z)²/h]`, `z = e^{-w h}`. Its error dynamics `(I - L C) A` have both
//! poles at `e^{-w h}`, the image of the continuous design's double pole at `-w`, for every
//! `h` and `w`: stable and well damped from 50 Hz to 1 kHz and bandwidths beyond 100 rad/s,
//! where a forward-Euler update (poles at `1 - w h`) would ring or diverge.

use nalgebra::{Matrix3, Vector3};

/// Why a sample was not used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObserverError {
    /// The sample's timestamp is not after the previous one.
    #[error("sample time {t_s} s is not after the previous sample at {previous_s} s")]
    TimeNotIncreasing { t_s: f64, previous_s: f64 },
    /// A value in the sample is NaN or infinite.
    #[error("non-finite value in observer input `{field}`")]
    NonFinite { field: &'static str },
    /// A bandwidth is not a positive finite number.
    #[error("observer bandwidth for axis {axis} must be positive and finite, got {value}")]
    BadBandwidth { axis: usize, value: f64 },
    /// The inertia matrix is not invertible.
    #[error("vehicle inertia matrix is singular or not finite")]
    SingularInertia,
}

/// One observer sample: what was measured at `t_s` and the known torques acting from then on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverInput {
    /// Sample timestamp (from the autopilot's message, not the arrival time), seconds.
    pub t_s: f64,
    /// Measured body rates, rad/s (FRD).
    pub omega: Vector3<f64>,
    /// Torque the propellers make, N·m, body frame.
    pub tau_prop: Vector3<f64>,
    /// The arm's model torque at the measured joints, N·m, body frame.
    pub tau_arm: Vector3<f64>,
    /// The arm's angular momentum from its measured joint motion, N·m·s, body frame (zero:
    /// its motion unknown or left out).
    pub arm_momentum: Vector3<f64>,
    /// The arm's share of the vehicle's inertia with the joints locked, kg·m² (zero: the
    /// configured inertia alone).
    pub arm_inertia: Matrix3<f64>,
}

/// Second-order observer state of one axis.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct AxisState {
    /// Estimated momentum, N·m·s.
    y_hat: f64,
    /// Estimated lumped torque, N·m.
    d_hat: f64,
}

impl AxisState {
    /// One step over `h` with the known acceleration `b` held since the previous sample,
    /// corrected by the measurement `y`. Error poles at `z = e^{-w h}` (both).
    fn step(&mut self, h: f64, w: f64, b: f64, y: f64) {
        let z = (-w * h).exp();
        let l1 = 1.0 - z * z;
        let l2 = (1.0 - z) * (1.0 - z) / h;
        let y_pred = self.y_hat + h * (self.d_hat + b);
        let d_pred = self.d_hat;
        let innovation = y - y_pred;
        self.y_hat = y_pred + l1 * innovation;
        self.d_hat = d_pred + l2 * innovation;
    }
}

/// The three-axis ESO. Feed it samples in timestamp order with [`Eso::update`].
#[derive(Debug, Clone)]
pub struct Eso {
    inertia: Matrix3<f64>,
    bandwidth: [f64; 3],
    /// Longer gaps than this restart the rate estimate from the measurement (the prediction
    /// over a long gap is meaningless); the disturbance estimate is kept.
    max_gap_s: f64,
    axes: [AxisState; 3],
    /// Timestamp and known torque of the previous accepted sample.
    previous: Option<(f64, Vector3<f64>)>,
    /// The inverse of the whole inertia `J` and the arm's momentum `h` of the last sample.
    last_j_inv: Matrix3<f64>,
    last_arm_momentum: Vector3<f64>,
}

impl Eso {
    /// An observer for a vehicle of inertia `inertia` (kg·m², body frame) with per-axis
    /// bandwidths `bandwidth` (rad/s, roll/pitch/yaw).
    pub fn new(
        inertia: Matrix3<f64>,
        bandwidth: [f64; 3],
        max_gap_s: f64,
    ) -> Result<Self, ObserverError> {
        let inertia_inv = inertia
            .try_inverse()
            .filter(|m| m.iter().all(|v| v.is_finite()))
            .ok_or(ObserverError::SingularInertia)?;
        let mut eso = Self {
            inertia,
            bandwidth: [1.0; 3],
            max_gap_s,
            axes: [AxisState::default(); 3],
            previous: None,
            last_j_inv: inertia_inv,
            last_arm_momentum: Vector3::zeros(),
        };
        for (axis, w) in bandwidth.into_iter().enumerate() {
            eso.set_bandwidth(axis, w)?;
        }
        Ok(eso)
    }

    /// Changes one axis's bandwidth (takes effect from the next sample).
    pub fn set_bandwidth(&mut self, axis: usize, w: f64) -> Result<(), ObserverError> {
        if !(w.is_finite() && w > 0.0) || axis >= 3 {
            return Err(ObserverError::BadBandwidth { axis, value: w });
        }
        self.bandwidth[axis] = w;
        Ok(())
    }

    /// Per-axis bandwidths, rad/s.
    pub fn bandwidth(&self) -> [f64; 3] {
        self.bandwidth
    }

    /// Forgets everything: the next sample starts the observer afresh.
    pub fn reset(&mut self) {
        self.axes = [AxisState::default(); 3];
        self.previous = None;
    }

    /// Whether at least one sample has been accepted since creation or the last reset.
    pub fn is_started(&self) -> bool {
        self.previous.is_some()
    }

    /// Takes one sample. Rejected samples leave the state untouched.
    pub fn update(&mut self, input: &ObserverInput) -> Result<(), ObserverError> {
        check_finite(input)?;
        let omega = input.omega;
        let j = self.inertia + input.arm_inertia;
        let j_inv = j
            .try_inverse()
            .filter(|m| m.iter().all(|v| v.is_finite()))
            .ok_or(ObserverError::SingularInertia)?;
        let y = j * omega + input.arm_momentum;
        let b = input.tau_prop + input.tau_arm - omega.cross(&y);
        match self.previous {
            Some((t_prev, _)) if input.t_s <= t_prev => {
                return Err(ObserverError::TimeNotIncreasing {
                    t_s: input.t_s,
                    previous_s: t_prev,
                });
            }
            Some((t_prev, b_prev)) if input.t_s - t_prev <= self.max_gap_s => {
                let h = input.t_s - t_prev;
                for (i, axis) in self.axes.iter_mut().enumerate() {
                    axis.step(h, self.bandwidth[i], b_prev[i], y[i]);
                }
            }
            _ => {
                for (i, axis) in self.axes.iter_mut().enumerate() {
                    axis.y_hat = y[i];
                }
            }
        }
        self.previous = Some((input.t_s, b));
        self.last_j_inv = j_inv;
        self.last_arm_momentum = input.arm_momentum;
        Ok(())
    }

    /// Estimated rates, rad/s.
    pub fn omega_hat(&self) -> Vector3<f64> {
        let y_hat = Vector3::from_fn(|i, _| self.axes[i].y_hat);
        self.last_j_inv * (y_hat - self.last_arm_momentum)
    }

    /// Estimated lumped disturbance as an angular acceleration of the whole vehicle, rad/s².
    pub fn disturbance_accel(&self) -> Vector3<f64> {
        self.last_j_inv * self.tau_lum()
    }

    /// Estimated lumped (non-arm) disturbance torque `τ̂_lum`, N·m, body frame.
    pub fn tau_lum(&self) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.axes[i].d_hat)
    }
}

fn check_finite(input: &ObserverInput) -> Result<(), ObserverError> {
    let fields: [(&'static str, bool); 6] = [
        ("t_s", input.t_s.is_finite()),
        ("omega", input.omega.iter().all(|v| v.is_finite())),
        ("tau_prop", input.tau_prop.iter().all(|v| v.is_finite())),
        ("tau_arm", input.tau_arm.iter().all(|v| v.is_finite())),
        (
            "arm_momentum",
            input.arm_momentum.iter().all(|v| v.is_finite()),
        ),
        (
            "arm_inertia",
            input.arm_inertia.iter().all(|v| v.is_finite()),
        ),
    ];
    match fields.iter().find(|(_, ok)| !ok) {
        Some((field, _)) => Err(ObserverError::NonFinite { field }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests;
