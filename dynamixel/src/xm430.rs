//! The XM430-W350's control table (e-manual: addresses, sizes, defaults, access, ranges) and
//! its units. Joint angle convention: raw 2048 is 0 rad.

use std::f64::consts::PI;
use thiserror::Error;

/// The model number an XM430-W350 reports.
pub const MODEL_NUMBER: u16 = 1020;
/// The firmware version the mock reports (≥ 45 supports the Fast instructions).
pub const MOCK_FIRMWARE: u8 = 52;

/// EEPROM registers can only be written with torque off.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Area {
    Eeprom,
    Ram,
}

/// Who may write a register.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    ReadOnly,
    ReadWrite,
}

/// The values a write may carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Valid {
    /// Any value the size holds.
    Any,
    /// An inclusive range; outside it the servo answers Data Range (4).
    Span(i64, i64),
    /// A list of values; others get Data Range (4).
    OneOf(&'static [i64]),
    /// Bounded by other registers (a limit); beyond them the servo answers Data Limit (6).
    Limited,
}

/// One control-table entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Register {
    pub name: &'static str,
    pub address: u16,
    pub size: u8,
    pub signed: bool,
    pub area: Area,
    pub access: Access,
    pub default: i64,
    pub valid: Valid,
}

impl Register {
    /// The raw value of this register in little-endian `bytes` of its size.
    pub fn decode(&self, bytes: &[u8]) -> Option<i64> {
        if bytes.len() != usize::from(self.size) {
            return None;
        }
        let mut v: i64 = 0;
        for (i, &b) in bytes.iter().enumerate() {
            v |= i64::from(b) << (8 * i);
        }
        if self.signed {
            let bits = 8 * u32::from(self.size);
            let shift = 64 - bits;
            v = (v << shift) >> shift;
        }
        Some(v)
    }

    /// The little-endian bytes of `value` in this register's size (two's complement).
    pub fn encode(&self, value: i64) -> Vec<u8> {
        value.to_le_bytes()[..usize::from(self.size)].to_vec()
    }

    /// True if `value` fits this register's size and sign.
    pub fn holds(&self, value: i64) -> bool {
        let bits = 8 * u32::from(self.size);
        if self.signed {
            let half = 1i64 << (bits - 1);
            (-half..half).contains(&value)
        } else {
            (0..(1i64 << bits)).contains(&value)
        }
    }
}

const fn reg(
    name: &'static str,
    address: u16,
    size: u8,
    area: Area,
    access: Access,
    default: i64,
    valid: Valid,
) -> Register {
    Register {
        name,
        address,
        size,
        signed: false,
        area,
        access,
        default,
        valid,
    }
}

const fn signed(mut r: Register) -> Register {
    r.signed = true;
    r
}

use Access::{ReadOnly as R, ReadWrite as RW};
use Area::{Eeprom as E, Ram as M};
use Valid::{Any, Limited, OneOf, Span};

pub const MODEL: Register = reg("Model Number", 0, 2, E, R, MODEL_NUMBER as i64, Any);
pub const MODEL_INFORMATION: Register = reg("Model Information", 2, 4, E, R, 0, Any);
pub const FIRMWARE_VERSION: Register =
    reg("Firmware Version", 6, 1, E, R, MOCK_FIRMWARE as i64, Any);
pub const ID: Register = reg("ID", 7, 1, E, RW, 1, Span(0, 252));
pub const BAUD_RATE: Register = reg("Baud Rate", 8, 1, E, RW, 1, Span(0, 7));
pub const RETURN_DELAY_TIME: Register = reg("Return Delay Time", 9, 1, E, RW, 250, Span(0, 254));
pub const DRIVE_MODE: Register = reg(
    "Drive Mode",
    10,
    1,
    E,
    RW,
    0,
    OneOf(&[0, 1, 4, 5, 8, 9, 12, 13]),
);
pub const OPERATING_MODE: Register = reg(
    "Operating Mode",
    11,
    1,
    E,
    RW,
    3,
    OneOf(&[0, 1, 3, 4, 5, 16]),
);
pub const SECONDARY_ID: Register = reg("Secondary ID", 12, 1, E, RW, 255, Span(0, 255));
pub const PROTOCOL_TYPE: Register = reg("Protocol Type", 13, 1, E, RW, 2, OneOf(&[1, 2]));
pub const HOMING_OFFSET: Register = signed(reg(
    "Homing Offset",
    20,
    4,
    E,
    RW,
    0,
    Span(-1_044_479, 1_044_479),
));
pub const MOVING_THRESHOLD: Register = reg("Moving Threshold", 24, 4, E, RW, 10, Span(0, 1023));
pub const TEMPERATURE_LIMIT: Register = reg("Temperature Limit", 31, 1, E, RW, 80, Span(0, 100));
pub const MAX_VOLTAGE_LIMIT: Register = reg("Max Voltage Limit", 32, 2, E, RW, 160, Span(95, 160));
pub const MIN_VOLTAGE_LIMIT: Register = reg("Min Voltage Limit", 34, 2, E, RW, 95, Span(95, 160));
pub const PWM_LIMIT: Register = reg("PWM Limit", 36, 2, E, RW, 885, Span(0, 885));
pub const CURRENT_LIMIT: Register = reg("Current Limit", 38, 2, E, RW, 1193, Span(0, 1193));
pub const VELOCITY_LIMIT: Register = reg("Velocity Limit", 44, 4, E, RW, 200, Span(0, 1023));
pub const MAX_POSITION_LIMIT: Register =
    reg("Max Position Limit", 48, 4, E, RW, 4095, Span(0, 4095));
pub const MIN_POSITION_LIMIT: Register = reg("Min Position Limit", 52, 4, E, RW, 0, Span(0, 4095));
pub const STARTUP_CONFIGURATION: Register =
    reg("Startup Configuration", 60, 1, E, RW, 0, Span(0, 3));
pub const SHUTDOWN: Register = reg("Shutdown", 63, 1, E, RW, 0x34, Span(0, 0x3F));
pub const TORQUE_ENABLE: Register = reg("Torque Enable", 64, 1, M, RW, 0, Span(0, 1));
pub const LED: Register = reg("LED", 65, 1, M, RW, 0, Span(0, 1));
pub const STATUS_RETURN_LEVEL: Register = reg("Status Return Level", 68, 1, M, RW, 2, Span(0, 2));
pub const REGISTERED_INSTRUCTION: Register = reg("Registered Instruction", 69, 1, M, R, 0, Any);
pub const HARDWARE_ERROR_STATUS: Register = reg("Hardware Error Status", 70, 1, M, R, 0, Any);
pub const VELOCITY_I_GAIN: Register = reg("Velocity I Gain", 76, 2, M, RW, 1920, Span(0, 16383));
pub const VELOCITY_P_GAIN: Register = reg("Velocity P Gain", 78, 2, M, RW, 100, Span(0, 16383));
pub const POSITION_D_GAIN: Register = reg("Position D Gain", 80, 2, M, RW, 0, Span(0, 16383));
pub const POSITION_I_GAIN: Register = reg("Position I Gain", 82, 2, M, RW, 0, Span(0, 16383));
pub const POSITION_P_GAIN: Register = reg("Position P Gain", 84, 2, M, RW, 800, Span(0, 16383));
pub const FEEDFORWARD_2ND_GAIN: Register =
    reg("Feedforward 2nd Gain", 88, 2, M, RW, 0, Span(0, 16383));
pub const FEEDFORWARD_1ST_GAIN: Register =
    reg("Feedforward 1st Gain", 90, 2, M, RW, 0, Span(0, 16383));
pub const BUS_WATCHDOG: Register = reg("Bus Watchdog", 98, 1, M, RW, 0, Span(0, 127));
pub const GOAL_PWM: Register = signed(reg("Goal PWM", 100, 2, M, RW, 0, Limited));
pub const GOAL_CURRENT: Register = signed(reg("Goal Current", 102, 2, M, RW, 0, Limited));
pub const GOAL_VELOCITY: Register = signed(reg("Goal Velocity", 104, 4, M, RW, 0, Limited));
pub const PROFILE_ACCELERATION: Register =
    reg("Profile Acceleration", 108, 4, M, RW, 0, Span(0, 32767));
pub const PROFILE_VELOCITY: Register = reg("Profile Velocity", 112, 4, M, RW, 0, Span(0, 32767));
pub const GOAL_POSITION: Register = signed(reg("Goal Position", 116, 4, M, RW, 2048, Limited));
pub const REALTIME_TICK: Register = reg("Realtime Tick", 120, 2, M, R, 0, Any);
pub const MOVING: Register = reg("Moving", 122, 1, M, R, 0, Any);
pub const MOVING_STATUS: Register = reg("Moving Status", 123, 1, M, R, 0, Any);
pub const PRESENT_PWM: Register = signed(reg("Present PWM", 124, 2, M, R, 0, Any));
pub const PRESENT_CURRENT: Register = signed(reg("Present Current", 126, 2, M, R, 0, Any));
pub const PRESENT_VELOCITY: Register = signed(reg("Present Velocity", 128, 4, M, R, 0, Any));
pub const PRESENT_POSITION: Register = signed(reg("Present Position", 132, 4, M, R, 2048, Any));
pub const VELOCITY_TRAJECTORY: Register = signed(reg("Velocity Trajectory", 136, 4, M, R, 0, Any));
pub const POSITION_TRAJECTORY: Register =
    signed(reg("Position Trajectory", 140, 4, M, R, 2048, Any));
pub const PRESENT_INPUT_VOLTAGE: Register = reg("Present Input Voltage", 144, 2, M, R, 120, Any);
pub const PRESENT_TEMPERATURE: Register = reg("Present Temperature", 146, 1, M, R, 30, Any);
pub const BACKUP_READY: Register = reg("Backup Ready", 147, 1, M, R, 0, Any);

/// Every register, in address order.
pub const TABLE: &[Register] = &[
    MODEL,
    MODEL_INFORMATION,
    FIRMWARE_VERSION,
    ID,
    BAUD_RATE,
    RETURN_DELAY_TIME,
    DRIVE_MODE,
    OPERATING_MODE,
    SECONDARY_ID,
    PROTOCOL_TYPE,
    HOMING_OFFSET,
    MOVING_THRESHOLD,
    TEMPERATURE_LIMIT,
    MAX_VOLTAGE_LIMIT,
    MIN_VOLTAGE_LIMIT,
    PWM_LIMIT,
    CURRENT_LIMIT,
    VELOCITY_LIMIT,
    MAX_POSITION_LIMIT,
    MIN_POSITION_LIMIT,
    STARTUP_CONFIGURATION,
    SHUTDOWN,
    TORQUE_ENABLE,
    LED,
    STATUS_RETURN_LEVEL,
    REGISTERED_INSTRUCTION,
    HARDWARE_ERROR_STATUS,
    VELOCITY_I_GAIN,
    VELOCITY_P_GAIN,
    POSITION_D_GAIN,
    POSITION_I_GAIN,
    POSITION_P_GAIN,
    FEEDFORWARD_2ND_GAIN,
    FEEDFORWARD_1ST_GAIN,
    BUS_WATCHDOG,
    GOAL_PWM,
    GOAL_CURRENT,
    GOAL_VELOCITY,
    PROFILE_ACCELERATION,
    PROFILE_VELOCITY,
    GOAL_POSITION,
    REALTIME_TICK,
    MOVING,
    MOVING_STATUS,
    PRESENT_PWM,
    PRESENT_CURRENT,
    PRESENT_VELOCITY,
    PRESENT_POSITION,
    VELOCITY_TRAJECTORY,
    POSITION_TRAJECTORY,
    PRESENT_INPUT_VOLTAGE,
    PRESENT_TEMPERATURE,
    BACKUP_READY,
];

/// One past the last address the mock's table defines (reads beyond it get Access).
pub const TABLE_END: u16 = 148;

/// The register starting at `address`.
pub fn register_at(address: u16) -> Option<&'static Register> {
    TABLE.iter().find(|r| r.address == address)
}

/// The register that covers byte `address`, if any.
pub fn register_covering(address: u16) -> Option<&'static Register> {
    TABLE
        .iter()
        .find(|r| (r.address..r.address + u16::from(r.size)).contains(&address))
}

/// A register by name, case-insensitive, spaces or underscores ("goal_position").
pub fn register_named(name: &str) -> Option<&'static Register> {
    let key = |s: &str| s.to_ascii_lowercase().replace([' ', '_', '-'], "");
    let want = key(name);
    TABLE.iter().find(|r| key(r.name) == want)
}

/// Hardware Error Status bits.
pub mod hardware_error {
    pub const INPUT_VOLTAGE: u8 = 1 << 0;
    pub const OVERHEATING: u8 = 1 << 2;
    pub const ENCODER: u8 = 1 << 3;
    pub const ELECTRICAL_SHOCK: u8 = 1 << 4;
    pub const OVERLOAD: u8 = 1 << 5;

    /// Every bit with a short name (for a 50-character STATUSTEXT) and what it says
    /// (e-manual, address 70).
    pub const ALL: [(u8, &str, &str); 5] = [
        (INPUT_VOLTAGE, "voltage", "input voltage out of range"),
        (OVERHEATING, "overheat", "overheating"),
        (ENCODER, "encoder", "motor encoder fault"),
        (ELECTRICAL_SHOCK, "shock", "electrical shock"),
        (OVERLOAD, "overload", "overload"),
    ];

    /// What the bits of `status` say, joined ("overheating, overload"; "unknown bits" for
    /// bits the table does not name).
    pub fn describe(status: u8) -> String {
        names(status, |(_, _, long)| long, ", ")
    }

    /// The short names of the bits of `status`, joined ("overheat+overload").
    pub fn short(status: u8) -> String {
        names(status, |(_, short, _)| short, "+")
    }

    fn names(
        status: u8,
        name: fn(&(u8, &'static str, &'static str)) -> &'static str,
        sep: &str,
    ) -> String {
        let mut named: Vec<&str> = ALL
            .iter()
            .filter(|(bit, _, _)| status & bit != 0)
            .map(name)
            .collect();
        let known = ALL.iter().fold(0, |m, (bit, _, _)| m | bit);
        if status & !known != 0 || named.is_empty() {
            named.push("unknown bits");
        }
        named.join(sep)
    }
}

/// Operating Mode values.
pub mod operating_mode {
    pub const CURRENT: u8 = 0;
    pub const VELOCITY: u8 = 1;
    pub const POSITION: u8 = 3;
    pub const EXTENDED_POSITION: u8 = 4;
    pub const CURRENT_BASED_POSITION: u8 = 5;
    pub const PWM: u8 = 16;
}

/// Drive Mode bit 2: the profile is given in milliseconds (time-based).
pub const DRIVE_MODE_TIME_BASED: u8 = 1 << 2;

/// The baud rates the Baud Rate register selects, by its value (0-7).
pub const BAUD_RATES: [u32; 8] = [
    9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000,
];

/// The baud rate a Baud Rate register value selects.
pub fn baud_of_code(code: u8) -> Option<u32> {
    BAUD_RATES.get(usize::from(code)).copied()
}

/// The Baud Rate register value for a baud rate.
pub fn code_of_baud(baud: u32) -> Option<u8> {
    BAUD_RATES
        .iter()
        .position(|&b| b == baud)
        .map(|code| code as u8)
}

/// The baud rates an XM430 supports, for a message: "9600, 57600, …, 4500000".
pub fn baud_rates_text() -> String {
    BAUD_RATES.map(|b| b.to_string()).join(", ")
}

/// Position pulses per revolution.
pub const PULSES_PER_REV: f64 = 4096.0;
/// Radians per position pulse.
pub const RAD_PER_PULSE: f64 = 2.0 * PI / PULSES_PER_REV;
/// Raw position of 0 rad.
pub const CENTER_RAW: i32 = 2048;
/// rev/min per velocity unit.
pub const RPM_PER_VELOCITY_UNIT: f64 = 0.229;
/// rad/s per velocity unit.
pub const RAD_S_PER_VELOCITY_UNIT: f64 = RPM_PER_VELOCITY_UNIT * 2.0 * PI / 60.0;
/// rev/min² per profile acceleration unit.
pub const REV_MIN2_PER_ACCELERATION_UNIT: f64 = 214.577;
/// rad/s² per profile acceleration unit.
pub const RAD_S2_PER_ACCELERATION_UNIT: f64 = REV_MIN2_PER_ACCELERATION_UNIT * 2.0 * PI / 3600.0;
/// Amperes per current unit (2.69 mA).
pub const A_PER_CURRENT_UNIT: f64 = 0.00269;

/// A physical value that cannot become a register value.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum UnitError {
    #[error("{what} is not a finite number ({value})")]
    NotFinite { what: &'static str, value: f64 },
    #[error("{what} {value} is beyond what the register holds ({min}..={max} raw)")]
    OutOfRange {
        what: &'static str,
        value: f64,
        min: i64,
        max: i64,
    },
}

fn to_raw(
    what: &'static str,
    value: f64,
    per_unit: f64,
    offset: f64,
    register: &Register,
) -> Result<i64, UnitError> {
    if !value.is_finite() {
        return Err(UnitError::NotFinite { what, value });
    }
    let raw = (value / per_unit + offset).round();
    let (min, max) = match register.valid {
        Valid::Span(lo, hi) => (lo, hi),
        _ if register.signed => (
            -(1i64 << (8 * register.size - 1)),
            (1i64 << (8 * register.size - 1)) - 1,
        ),
        _ => (0, (1i64 << (8 * register.size)) - 1),
    };
    if raw < min as f64 || raw > max as f64 {
        return Err(UnitError::OutOfRange {
            what,
            value,
            min,
            max,
        });
    }
    Ok(raw as i64)
}

/// Position raw → rad (2048 = 0 rad).
pub fn raw_to_rad(raw: i32) -> f64 {
    f64::from(raw - CENTER_RAW) * RAD_PER_PULSE
}

/// Position rad → raw, rounded; refuses NaN and values a Goal Position cannot hold.
pub fn rad_to_raw(rad: f64) -> Result<i32, UnitError> {
    to_raw(
        "position (rad)",
        rad,
        RAD_PER_PULSE,
        f64::from(CENTER_RAW),
        &GOAL_POSITION,
    )
    .map(|r| r as i32)
}

/// Velocity raw → rad/s.
pub fn velocity_raw_to_rad_s(raw: i32) -> f64 {
    f64::from(raw) * RAD_S_PER_VELOCITY_UNIT
}

/// Velocity rad/s → raw.
pub fn rad_s_to_velocity_raw(rad_s: f64) -> Result<i32, UnitError> {
    to_raw(
        "velocity (rad/s)",
        rad_s,
        RAD_S_PER_VELOCITY_UNIT,
        0.0,
        &GOAL_VELOCITY,
    )
    .map(|r| r as i32)
}

/// Current raw → A.
pub fn current_raw_to_a(raw: i16) -> f64 {
    f64::from(raw) * A_PER_CURRENT_UNIT
}

/// Current A → raw.
pub fn a_to_current_raw(amps: f64) -> Result<i16, UnitError> {
    to_raw("current (A)", amps, A_PER_CURRENT_UNIT, 0.0, &GOAL_CURRENT).map(|r| r as i16)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_sorted_without_overlaps_and_defaults_fit() {
        for w in TABLE.windows(2) {
            assert!(
                w[0].address + u16::from(w[0].size) <= w[1].address,
                "{} overlaps {}",
                w[0].name,
                w[1].name
            );
        }
        for r in TABLE {
            assert!(r.holds(r.default), "{} default", r.name);
            assert_eq!(
                r.decode(&r.encode(r.default)),
                Some(r.default),
                "{}",
                r.name
            );
        }
        let last = TABLE.last().unwrap();
        assert_eq!(last.address + u16::from(last.size), TABLE_END);
    }

    #[test]
    fn documented_defaults() {
        assert_eq!(MODEL.default, 1020);
        assert_eq!(RETURN_DELAY_TIME.default, 250);
        assert_eq!(OPERATING_MODE.default, 3);
        assert_eq!(CURRENT_LIMIT.default, 1193);
        assert_eq!(SHUTDOWN.default, 0x34);
        assert_eq!(POSITION_P_GAIN.default, 800);
        assert_eq!(register_named("goal_position"), Some(&GOAL_POSITION));
        assert_eq!(register_covering(118), Some(&GOAL_POSITION));
        assert_eq!(register_covering(14), None);
    }

    #[test]
    fn signed_decoding() {
        assert_eq!(PRESENT_VELOCITY.decode(&[0xFF, 0xFF, 0xFF, 0xFF]), Some(-1));
        assert_eq!(PRESENT_CURRENT.decode(&[0x00, 0x80]), Some(-32768));
        assert_eq!(MODEL.decode(&[0xFC, 0x03]), Some(1020));
        assert_eq!(MODEL.decode(&[0xFC]), None);
    }

    #[test]
    fn units() {
        assert_eq!(raw_to_rad(2048), 0.0);
        assert!((raw_to_rad(3072) - PI / 2.0).abs() < 1e-12);
        assert_eq!(rad_to_raw(-PI).unwrap(), 0);
        assert_eq!(rad_to_raw(raw_to_rad(1234)).unwrap(), 1234);
        assert!(matches!(
            rad_to_raw(f64::NAN),
            Err(UnitError::NotFinite { .. })
        ));
        assert!(matches!(
            rad_to_raw(1e12),
            Err(UnitError::OutOfRange { .. })
        ));
        // 0.229 rpm per unit: 200 units = 45.8 rpm.
        assert!((velocity_raw_to_rad_s(200) - 45.8 * 2.0 * PI / 60.0).abs() < 1e-9);
        assert_eq!(a_to_current_raw(0.538).unwrap(), 200);
        assert!((current_raw_to_a(1193) - 3.209).abs() < 1e-3);
        // t_accel = 64 · PV / PA ms, from the units.
        let (pv, pa) = (100.0, 50.0);
        let t_ms = pv * RAD_S_PER_VELOCITY_UNIT / (pa * RAD_S2_PER_ACCELERATION_UNIT) * 1000.0;
        assert!((t_ms - 64.0 * pv / pa).abs() < 0.1, "{t_ms}");
        assert_eq!(baud_of_code(3), Some(1_000_000));
        assert_eq!(code_of_baud(4_000_000), Some(6));
        assert_eq!((baud_of_code(7), baud_of_code(8)), (Some(4_500_000), None));
        assert_eq!(code_of_baud(1_000_001), None);
        assert_eq!(
            baud_rates_text(),
            "9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000, 4500000"
        );
    }
}
