//! What `aadc doctor` saw on the autopilot link and the servo bus: plain data, gathered by the
//! I/O side and judged by `checks`, so every judgement can be tested on made-up observations.

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavLandedState};

/// One message of a stream as it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrival {
    /// When it arrived, s on the doctor's monotonic clock.
    pub at_s: f64,
    /// The sender's own timestamp (time_boot_ms / time_usec), s, when the message has one.
    pub sender_time_s: Option<f64>,
}

/// How the autopilot answered MAV_CMD_SET_MESSAGE_INTERVAL for a stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IntervalAnswer {
    Accepted,
    /// COMMAND_ACK with another result (its MAV_RESULT name).
    Refused(String),
    NotAnswered,
}

/// One input stream the daemon needs.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamObservation {
    pub message_id: u32,
    pub answer: IntervalAnswer,
    /// Arrivals within the measurement window.
    pub arrivals: Vec<Arrival>,
}

/// The flight stack behind the heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutopilotKind {
    Px4,
    ArduPilot,
    Other,
}

impl AutopilotKind {
    /// The kind a heartbeat's `autopilot` field names.
    pub fn of(autopilot: MavAutopilot) -> AutopilotKind {
        match autopilot {
            MavAutopilot::MAV_AUTOPILOT_PX4 => AutopilotKind::Px4,
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => AutopilotKind::ArduPilot,
            _ => AutopilotKind::Other,
        }
    }

    /// The heartbeat's `autopilot` value of a known kind; `None` for `Other`.
    pub fn mav_autopilot(self) -> Option<MavAutopilot> {
        match self {
            AutopilotKind::Px4 => Some(MavAutopilot::MAV_AUTOPILOT_PX4),
            AutopilotKind::ArduPilot => Some(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA),
            AutopilotKind::Other => None,
        }
    }
}

/// The autopilot's heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AutopilotHeartbeat {
    pub system_id: u8,
    pub component_id: u8,
    pub kind: AutopilotKind,
    pub armed: bool,
}

/// One report of the motors, read as the daemon reads it (`core::inputs::MotorReader`): the
/// rotor speeds in motor order, rad/s, or why the report gives none.
pub type MotorSample = Result<Vec<f64>, crate::core::inputs::MotorError>;

/// Everything seen on the autopilot link.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkObservation {
    /// The connection could not be opened at all.
    CouldNotOpen { url: String, error: String },
    Listened {
        url: String,
        /// How long the doctor waited for a heartbeat before giving up, s.
        heartbeat_wait_s: f64,
        heartbeat: Option<AutopilotHeartbeat>,
        /// Heartbeats from others (ground stations, companions) seen meanwhile.
        other_heartbeats: usize,
        /// MAVLink 1 frames seen (the daemon ignores them).
        mavlink1_frames: usize,
        /// Length of the measurement window, s (0 when there was no heartbeat).
        window_s: f64,
        streams: Vec<StreamObservation>,
        /// The torque source's reports within the window.
        motor_samples: Vec<MotorSample>,
        /// The autopilot's output-mapping and thrust-curve parameters that answered, decoded.
        autopilot_params: Vec<(String, f64)>,
        /// The last landed state the autopilot sent (EXTENDED_SYS_STATE), if any.
        landed_state: Option<MavLandedState>,
    },
}

/// The value the autopilot answered for parameter `name`, if it did (`autopilot_params`).
pub fn answered(params: &[(String, f64)], name: &str) -> Option<f64> {
    params.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
}

/// The USB-serial adapter the servo bus is on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AdapterLatency {
    /// The FTDI driver's latency timer, ms.
    Ftdi { latency_timer_ms: u32 },
    /// Not an FTDI adapter (a pseudo-terminal, a CDC-ACM device): nothing to tune.
    NotFtdi,
}

/// What one servo said at the configured baud.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoState {
    pub model_number: u16,
    pub firmware: u8,
    /// Return Delay Time register, units of 2 µs.
    pub return_delay_raw: u8,
    /// Shutdown register: the error bits it turns its torque off for.
    pub shutdown: u8,
    /// Hardware Error Status register bits.
    pub hardware_error: u8,
}

/// One configured servo ID.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ServoFound {
    Answered(ServoState),
    /// Silent at the configured baud, but answered a ping at this one.
    AtOtherBaud(u32),
    Silent,
    /// It answered the ping, but reading its registers failed.
    ReadFailed(String),
}

/// Everything seen on the servo bus.
#[derive(Debug, Clone, PartialEq)]
pub enum BusObservation {
    CouldNotOpen {
        path: String,
        error: String,
    },
    Probed {
        path: String,
        adapter: AdapterLatency,
        servos: Vec<(u8, ServoFound)>,
    },
}

/// The configured home pose evaluated on the arm model.
#[derive(Debug, Clone, PartialEq)]
pub struct HomePose {
    pub q_rad: [f64; 4],
    pub q_min_rad: [f64; 4],
    pub q_max_rad: [f64; 4],
    /// Each link's centre of mass, z in the body frame (down), m.
    pub link_com_z_m: [f64; 4],
    /// The propeller-plane margin d_s the constraint asks of every link, m.
    pub d_s_m: f64,
}

/// All the doctor gathered.
#[derive(Debug, Clone, PartialEq)]
pub struct Observations {
    pub link: LinkObservation,
    pub bus: BusObservation,
    pub home: HomePose,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kind_and_its_heartbeat_value_map_both_ways() {
        for kind in [AutopilotKind::Px4, AutopilotKind::ArduPilot] {
            assert_eq!(AutopilotKind::of(kind.mav_autopilot().unwrap()), kind);
        }
        assert_eq!(
            AutopilotKind::of(MavAutopilot::MAV_AUTOPILOT_GENERIC),
            AutopilotKind::Other
        );
        assert_eq!(AutopilotKind::Other.mav_autopilot(), None);
    }
}
