//! After the flight: the flight log (or a replay's trace, which has the same columns) as
//! figures and a summary a person reads at a glance. `aadc log plot` shows a flown log,
//! `aadc replay` what the daemon would have done; both draw and summarise here.

pub mod effect;
pub mod figures;
pub mod ranks;
pub mod summary;

use nalgebra::{Quaternion, UnitQuaternion};

use crate::config::Config;
use crate::flightlog::read::{FlightLogData, LogRow};
use crate::model::ArmModel;

/// The arm model the logged poses' torques are computed with: the configuration's arm,
/// payload and gravity, as the daemon computes `TAU_CMD`.
pub struct PoseTorque {
    model: ArmModel,
    /// The payload assumed held throughout (the log does not say when the gripper opened).
    pub load_kg: f64,
    gravity_m_s2: f64,
    /// What the vehicle weighs with its arm and that payload, N: the thrust that holds it up
    /// ([`effect`] tells flight from the ground by it).
    pub weight_n: f64,
}

impl PoseTorque {
    pub fn new(config: &Config) -> Self {
        Self {
            model: ArmModel::new(config),
            load_kg: config.arm.payload_kg,
            gravity_m_s2: config.vehicle.gravity_m_s2,
            weight_n: (config.mass_with_arm_kg() + config.arm.payload_kg)
                * config.vehicle.gravity_m_s2,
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

/// A log's figures and summary, gathered a cycle at a time ([`Gathered::push`]) in memory
/// that does not grow with the log's length.
pub struct Gathered<'a> {
    stats: summary::Stats,
    series: figures::Series<'a>,
    /// `None` for a replay: its states are the replayed daemon's, its propellers the recorded
    /// flight's, which flew under another daemon's swing (or none).
    effect: Option<effect::SwingEffect>,
}

impl<'a> Gathered<'a> {
    /// For a log with `extra_columns`, the poses' torques computed with `pose`.
    pub fn new(extra_columns: &[String], pose: &'a PoseTorque) -> Self {
        Self {
            stats: summary::Stats::default(),
            series: figures::Series::new(extra_columns, pose),
            effect: Some(effect::SwingEffect::new(pose.weight_n)),
        }
    }

    /// Adds one cycle (rows in log order).
    pub fn push(&mut self, r: &LogRow) {
        self.stats.push(r);
        self.series.push(r);
        if let Some(e) = &mut self.effect {
            e.push(r);
        }
    }

    /// Finds the summary's median and percentiles: `second_pass` gives the rows again, in the
    /// same order, for those the first pass could not pin exactly (see
    /// [`summary::Stats::finish`]).
    pub fn finish(
        self,
        second_pass: impl FnOnce(&mut dyn FnMut(&LogRow)) -> anyhow::Result<()>,
    ) -> anyhow::Result<Ready<'a>> {
        Ok(Ready {
            done: self.stats.finish(second_pass)?,
            series: self.series,
            effect: self.effect,
        })
    }

    /// A replay's rows (`data`, in memory), gathered and finished, without the swing's effect
    /// (a replay's states are not those its propellers flew under).
    pub fn of_replay(data: &FlightLogData, pose: &'a PoseTorque) -> anyhow::Result<Ready<'a>> {
        let mut gathered = Self::new(&data.extra_columns, pose);
        gathered.effect = None;
        data.rows.iter().for_each(|r| gathered.push(r));
        gathered.finish(|sink| {
            data.rows.iter().for_each(sink);
            Ok(())
        })
    }
}

/// A gathered log, ready to draw and summarise.
pub struct Ready<'a> {
    done: summary::Finished,
    series: figures::Series<'a>,
    effect: Option<effect::SwingEffect>,
}

impl Ready<'_> {
    /// Writes the figures into `dir` and returns the summary that lists them: `title` heads
    /// it, `notes` follow the title and the reader's `warnings` close it.
    pub fn write(
        self,
        dir: &std::path::Path,
        title: &str,
        warnings: &[String],
        notes: &[String],
    ) -> anyhow::Result<String> {
        let figures = self.series.write(dir, self.done.stats())?;
        let listed: Vec<(&str, &str)> = figures.iter().map(|f| (f.file, f.caption)).collect();
        let mut effect = String::new();
        if let Some(e) = &self.effect {
            e.render(&mut effect);
        }
        let sections = summary::Sections {
            notes,
            effect: &effect,
            figures: &listed,
        };
        Ok(summary::render(title, &self.done, warnings, &sections))
    }
}
