//! Builds a run's trace: the SITL's true state sampled at a fixed rate, joined with what the
//! daemon said about itself (its cycle log and its telemetry), held from its last report.

use mavlink::dialects::ardupilotmega::MavMessage;

use sitl::truth::TruthRow;

use super::trace::TraceRow;
use crate::core::CycleRecord;

/// Trace samples per simulated second.
pub const TRACE_HZ: f64 = 100.0;

/// The true state at one instant, as the runner reads it off the SITL.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    pub row: TruthRow,
    /// The propellers' torque on the body, N·m.
    pub propeller_torque_nm: [f64; 3],
    /// The vehicle's rotors: the first `motors` of `row.motors`.
    pub motors: usize,
}

/// The daemon's latest word on each quantity.
#[derive(Debug, Clone, Copy, Default)]
struct DaemonView {
    joint_desired_rad: Option<[f64; 4]>,
    lumped_estimate_nm: [f64; 3],
    swing_torque_nm: [f64; 3],
    objective: Option<f64>,
}

#[derive(Default)]
pub struct Recorder {
    daemon: DaemonView,
    rows: Vec<TraceRow>,
    solve_times: Vec<(f64, f64)>,
}

impl Recorder {
    /// One of the daemon's cycle records, logged at scenario time `t_s`.
    pub fn on_cycle(&mut self, t_s: f64, record: &CycleRecord) {
        if let Some(q) = record.q_cmd {
            self.daemon.joint_desired_rad = Some(q);
        }
        self.daemon.lumped_estimate_nm = record.tau_lum.into();
        if record.solve_us > 0.0 {
            self.solve_times.push((t_s, record.solve_us));
        }
    }

    /// The objective of the daemon's latest solution.
    pub fn on_objective(&mut self, objective: f64) {
        self.daemon.objective = Some(objective);
    }

    /// A message the daemon sent (its telemetry).
    pub fn on_daemon_message(&mut self, msg: &MavMessage) {
        if let MavMessage::DEBUG_VECT(v) = msg {
            let name = String::from_utf8_lossy(v.name.as_ref());
            if name.trim_end_matches('\0') == "TAU_CMD" {
                self.daemon.swing_torque_nm = [f64::from(v.x), f64::from(v.y), f64::from(v.z)];
            }
        }
    }

    /// Takes a sample of `truth` (the runner calls this at [`TRACE_HZ`]).
    pub fn sample(&mut self, truth: &Truth) {
        let (d, r) = (&self.daemon, &truth.row);
        self.rows.push(TraceRow {
            t_s: r.t_s,
            position_m: r.position,
            attitude_rad: r.euler,
            rates_rad_s: r.rate,
            motor_rad_s: r.motors,
            motors: truth.motors,
            control_torque_nm: [truth.propeller_torque_nm[0], truth.propeller_torque_nm[1]],
            joint_desired_rad: d.joint_desired_rad.unwrap_or(r.joints),
            joint_rad: r.joints,
            lumped_estimate_nm: d.lumped_estimate_nm,
            swing_torque_nm: d.swing_torque_nm,
            disturbance_nm: r.disturbance,
            objective: d.objective,
        });
    }

    /// The rows and the solve times.
    pub fn finish(self) -> (Vec<TraceRow>, Vec<(f64, f64)>) {
        (self.rows, self.solve_times)
    }
}
