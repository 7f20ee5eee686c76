//! After the flight: the flight log (or a replay's trace, which has the same columns) as
//! figures and a summary a person reads at a glance. `aadc log plot` shows a flown log,
//! `aadc replay` what the daemon would have done; both draw and summarise here.

pub mod figures;
pub mod summary;

use nalgebra::{Quaternion, UnitQuaternion};

use crate::config::Config;
use crate::model::ArmModel;

/// The arm model the logged poses' torques are computed with: the configuration's arm,
/// payload and gravity, as the daemon computes `TAU_CMD`.
pub struct PoseTorque {
    model: ArmModel,
    /// The payload assumed held throughout (the log does not say when the gripper opened).
    pub load_kg: f64,
    gravity_m_s2: f64,
}

impl PoseTorque {
    pub fn new(config: &Config) -> Self {
        Self {
            model: ArmModel::new(config),
            load_kg: config.arm.payload_kg,
            gravity_m_s2: config.vehicle.gravity_m_s2,
        }
    }

    /// The hover coupling torque of pose `q` at attitude `(w, x, y, z)`, N·m; NaN where the
    /// log has no pose or no attitude.
    pub fn torque_nm(&self, q: &[f64; 4], attitude: &[f64; 4]) -> [f64; 3] {
        if q.iter().chain(attitude).any(|v| !v.is_finite()) {
            return [f64::NAN; 3];
        }
        let [w, x, y, z] = *attitude;
        let att = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let g = crate::core::gravity_in_body(&att, self.gravity_m_s2);
        self.model.torque(q, self.load_kg, &g.into())
    }
}

/// Writes the figures of `data` and then `summary.md` into `out` (created if missing; see
/// [`crate::outdir`]); returns the summary's text. `title` heads it, `notes` follow the title.
pub fn write_summary_and_figures(
    out: &std::path::Path,
    title: &str,
    data: &crate::flightlog::read::FlightLogData,
    pose: &PoseTorque,
    notes: &[String],
) -> anyhow::Result<String> {
    let out_dir = crate::outdir::OutDir::begin(out, "summary.md", &[])?;
    let figures = figures::write_all(out, data, pose)?;
    let listed: Vec<(&str, &str)> = figures.iter().map(|f| (f.file, f.caption)).collect();
    let text = summary::render(title, data, notes, &listed);
    out_dir.finish(text.as_bytes())?;
    Ok(text)
}
