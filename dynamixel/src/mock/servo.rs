//! One simulated XM430-W350: its control table with the access rules, and the motion that
//! Goal Position starts. Pure: every call that depends on time takes it.

use super::profile::{Kinematics, Motion, ProfileSpec, Timeline};
use crate::protocol::ErrorCode;
use crate::xm430::{self, Access, Area, Register, Valid, operating_mode};

/// Raw pulses per second per velocity unit.
const PULSES_S_PER_VELOCITY_UNIT: f64 = xm430::RPM_PER_VELOCITY_UNIT * xm430::PULSES_PER_REV / 60.0;
/// Raw pulses per second² per acceleration unit.
const PULSES_S2_PER_ACCELERATION_UNIT: f64 =
    xm430::REV_MIN2_PER_ACCELERATION_UNIT * xm430::PULSES_PER_REV / 3600.0;
const TABLE_LEN: usize = xm430::TABLE_END as usize;

/// Faults a test can inject.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    /// The next this many replies are lost on the wire.
    pub drop_replies: u32,
    /// The next this many replies arrive with one bit flipped.
    pub corrupt_replies: u32,
    /// Added to every reply's delay (s).
    pub extra_delay_s: f64,
    /// Unplugged: hears nothing, says nothing.
    pub disconnected: bool,
    /// Firmware without Fast Sync/Bulk Read (before v45): takes no part in them.
    pub no_fast_read: bool,
    /// Refuses (Access error) a read that touches an address no register covers (the gap
    /// at 66-67, say), as ROBOTIS's e-manual lists "reading an address that has not been
    /// defined" under the Access error; by default gaps read as 0.
    pub strict_reads: bool,
}

/// A simulated servo.
#[derive(Debug, Clone)]
pub struct MockServo {
    table: [u8; TABLE_LEN],
    backup: Option<[u8; TABLE_LEN]>,
    registered: Option<(u16, Vec<u8>)>,
    /// The motions Goal Position (or a hold) started, so that a state is answered for the
    /// time asked even when a caller's clock is behind the bus's ([`Timeline`]).
    motion: Timeline,
    now_s: f64,
    pub faults: Faults,
}

impl MockServo {
    /// A servo fresh from the factory, then given `id` and the baud code `baud_code`.
    pub fn new(id: u8, baud_code: u8, now_s: f64) -> MockServo {
        let mut s = MockServo {
            table: [0; TABLE_LEN],
            backup: None,
            registered: None,
            motion: Timeline::new(Motion::hold(now_s, f64::from(xm430::CENTER_RAW))),
            now_s,
            faults: Faults::default(),
        };
        for r in xm430::TABLE {
            s.set(r, r.default);
        }
        s.set(&xm430::ID, i64::from(id));
        s.set(&xm430::BAUD_RATE, i64::from(baud_code));
        s.refresh(now_s);
        s
    }

    pub fn id(&self) -> u8 {
        self.table[usize::from(xm430::ID.address)]
    }

    /// The raw value of a register, as the servo holds it now.
    pub fn get(&self, r: &Register) -> i64 {
        let a = usize::from(r.address);
        r.decode(&self.table[a..a + usize::from(r.size)])
            .unwrap_or(0)
    }

    fn set(&mut self, r: &Register, value: i64) {
        let a = usize::from(r.address);
        self.table[a..a + usize::from(r.size)].copy_from_slice(&r.encode(value));
    }

    pub fn torque_enabled(&self) -> bool {
        self.get(&xm430::TORQUE_ENABLE) == 1
    }

    pub fn hardware_error(&self) -> u8 {
        self.get(&xm430::HARDWARE_ERROR_STATUS) as u8
    }

    /// An error bit its Shutdown register selects stands: its torque stays off until a Reboot.
    pub fn shut_down(&self) -> bool {
        self.hardware_error() & self.get(&xm430::SHUTDOWN) as u8 != 0
    }

    /// The alert bit every status packet carries while a hardware error stands.
    pub fn alert(&self) -> bool {
        self.hardware_error() != 0
    }

    pub fn status_return_level(&self) -> u8 {
        self.get(&xm430::STATUS_RETURN_LEVEL) as u8
    }

    pub fn return_delay_s(&self) -> f64 {
        self.get(&xm430::RETURN_DELAY_TIME) as f64 * 2e-6
    }

    pub fn baud_code(&self) -> u8 {
        self.get(&xm430::BAUD_RATE) as u8
    }

    /// Position, velocity and acceleration of the output shaft at the last `advance`.
    pub fn kinematics(&self) -> Kinematics {
        self.motion.at(self.now_s)
    }

    pub fn present_position_rad(&self) -> f64 {
        (self.kinematics().position - f64::from(xm430::CENTER_RAW)) * xm430::RAD_PER_PULSE
    }

    pub fn present_velocity_rad_s(&self) -> f64 {
        self.kinematics().velocity * xm430::RAD_PER_PULSE
    }

    pub fn present_acceleration_rad_s2(&self) -> f64 {
        self.kinematics().acceleration * xm430::RAD_PER_PULSE
    }

    pub fn goal_position_rad(&self) -> f64 {
        xm430::raw_to_rad(self.get(&xm430::GOAL_POSITION) as i32)
    }

    /// Puts the shaft at `rad`, at rest (a test or the SITL sets the initial pose).
    pub fn place_at_rad(&mut self, rad: f64) {
        let raw = rad / xm430::RAD_PER_PULSE + f64::from(xm430::CENTER_RAW);
        self.motion = Timeline::new(Motion::hold(self.now_s, raw));
        self.set(&xm430::GOAL_POSITION, raw.round() as i64);
        self.refresh(self.now_s);
    }

    /// Answers as another model from now on (Model Number and ping), as a servo of the wrong
    /// type on the bus would.
    pub fn set_model_number(&mut self, model: u16) {
        self.set(&xm430::MODEL, i64::from(model));
    }

    /// A hardware fault (bits of Hardware Error Status). If Shutdown selects it, torque
    /// drops and the shaft stops; only Reboot clears it.
    pub fn inject_hardware_error(&mut self, bits: u8) {
        let now = self.now_s;
        self.set(
            &xm430::HARDWARE_ERROR_STATUS,
            i64::from(self.hardware_error() | bits),
        );
        if self.get(&xm430::SHUTDOWN) as u8 & bits != 0 {
            self.torque_off(now);
        }
    }

    /// Clears hardware error bits the servo kept its torque for (not in Shutdown), as a
    /// firmware would that clears such a bit once its cause ends (the supply back in range).
    /// The reference documents only Reboot clearing the register, so this is for a client's
    /// tests of what it does when the bit goes; bits Shutdown selects stay until a Reboot.
    pub fn clear_hardware_error(&mut self, bits: u8) {
        let kept = bits & !(self.get(&xm430::SHUTDOWN) as u8);
        let left = self.hardware_error() & !kept;
        self.set(&xm430::HARDWARE_ERROR_STATUS, i64::from(left));
    }

    fn torque_off(&mut self, now: f64) {
        let p = self.motion.at(now).position;
        self.motion.push(Motion::hold(now, p));
        self.set(&xm430::TORQUE_ENABLE, 0);
    }

    /// Moves time on to `now_s` and updates the Present registers.
    pub fn advance(&mut self, now_s: f64) {
        self.now_s = now_s;
        self.refresh(now_s);
    }

    fn refresh(&mut self, now: f64) {
        let k = self.motion.at(now);
        let present = k.position.round() as i64;
        let velocity = (k.velocity / PULSES_S_PER_VELOCITY_UNIT).round() as i64;
        let threshold = self.get(&xm430::MOVING_THRESHOLD);
        let motion = self.motion.motion_at(now);
        let running = motion.is_running(now);
        let kind = motion.kind;
        let goal = self.get(&xm430::GOAL_POSITION);
        let in_position = (goal - present).abs() <= threshold;
        self.set(&xm430::PRESENT_POSITION, present);
        self.set(&xm430::POSITION_TRAJECTORY, present);
        self.set(&xm430::PRESENT_VELOCITY, velocity);
        self.set(&xm430::VELOCITY_TRAJECTORY, velocity);
        self.set(
            &xm430::MOVING,
            i64::from(running || velocity.abs() > threshold),
        );
        let status = u8::from(in_position) | (u8::from(running) << 1) | ((kind as u8) << 4);
        self.set(&xm430::MOVING_STATUS, i64::from(status));
        self.set(
            &xm430::REALTIME_TICK,
            ((now * 1000.0) as i64).rem_euclid(32768),
        );
        self.set(
            &xm430::REGISTERED_INSTRUCTION,
            i64::from(self.registered.is_some()),
        );
    }

    /// Read `length` bytes from `address`. Gaps between registers read as 0, or are refused
    /// with [`Faults::strict_reads`].
    pub fn read(&mut self, address: u16, length: u16, now: f64) -> Result<Vec<u8>, ErrorCode> {
        let end = usize::from(address) + usize::from(length);
        if length == 0 || end > TABLE_LEN {
            return Err(ErrorCode::Access);
        }
        let undefined = |a: u16| xm430::register_covering(a).is_none();
        if self.faults.strict_reads && (address..address + length).any(undefined) {
            return Err(ErrorCode::Access);
        }
        self.advance(now.max(self.now_s));
        Ok(self.table[usize::from(address)..end].to_vec())
    }

    /// Checks a write against the access rules without applying it.
    fn check_write(
        &self,
        address: u16,
        data: &[u8],
    ) -> Result<Vec<(&'static Register, i64)>, ErrorCode> {
        let end = u32::from(address) + data.len() as u32;
        if data.is_empty() || end > u32::from(xm430::TABLE_END) {
            return Err(ErrorCode::Access);
        }
        let mut writes = Vec::new();
        let mut a = address;
        while u32::from(a) < end {
            let r = xm430::register_at(a).ok_or(if xm430::register_covering(a).is_some() {
                ErrorCode::DataLength
            } else {
                ErrorCode::Access
            })?;
            let offset = usize::from(a - address);
            let bytes = data
                .get(offset..offset + usize::from(r.size))
                .ok_or(ErrorCode::DataLength)?;
            if r.access == Access::ReadOnly || (r.area == Area::Eeprom && self.torque_enabled()) {
                return Err(ErrorCode::Access);
            }
            let value = r.decode(bytes).ok_or(ErrorCode::DataLength)?;
            self.check_value(r, value)?;
            writes.push((r, value));
            a += u16::from(r.size);
        }
        Ok(writes)
    }

    fn check_value(&self, r: &Register, value: i64) -> Result<(), ErrorCode> {
        let ok = match r.valid {
            Valid::Any => true,
            Valid::Span(lo, hi) => (lo..=hi).contains(&value),
            Valid::OneOf(values) => values.contains(&value),
            Valid::Limited => {
                let (lo, hi) = self.limits_of(r);
                if !(lo..=hi).contains(&value) {
                    return Err(ErrorCode::DataLimit);
                }
                true
            }
        };
        if ok {
            Ok(())
        } else {
            Err(ErrorCode::DataRange)
        }
    }

    /// The range a limited goal register accepts, from the limit registers and the mode.
    fn limits_of(&self, r: &Register) -> (i64, i64) {
        let symmetric = |limit: &Register| (-self.get(limit), self.get(limit));
        match r.address {
            a if a == xm430::GOAL_POSITION.address => {
                match self.get(&xm430::OPERATING_MODE) as u8 {
                    operating_mode::EXTENDED_POSITION | operating_mode::CURRENT_BASED_POSITION => {
                        (-1_048_575, 1_048_575)
                    }
                    _ => (
                        self.get(&xm430::MIN_POSITION_LIMIT),
                        self.get(&xm430::MAX_POSITION_LIMIT),
                    ),
                }
            }
            a if a == xm430::GOAL_VELOCITY.address => symmetric(&xm430::VELOCITY_LIMIT),
            a if a == xm430::GOAL_CURRENT.address => symmetric(&xm430::CURRENT_LIMIT),
            _ => symmetric(&xm430::PWM_LIMIT),
        }
    }

    /// Writes `data` at `address` with the servo's access rules; all or nothing.
    pub fn write(&mut self, address: u16, data: &[u8], now: f64) -> Result<(), ErrorCode> {
        self.advance(now.max(self.now_s));
        let writes = self.check_write(address, data)?;
        for (r, value) in writes {
            self.apply(r, value, now);
        }
        self.refresh(now);
        Ok(())
    }

    fn apply(&mut self, r: &Register, value: i64, now: f64) {
        if r.address == xm430::TORQUE_ENABLE.address {
            match (value, self.torque_enabled()) {
                // A shut-down servo (an error bit its Shutdown selects) stays off until a
                // Reboot; one with a bit it keeps its torque for (the input voltage) takes it.
                (1, false) if self.shut_down() => return,
                (1, false) => {
                    // Torque on: hold where the shaft is.
                    let p = self.motion.at(now).position;
                    self.motion.push(Motion::hold(now, p));
                    self.set(&xm430::GOAL_POSITION, p.round() as i64);
                }
                (0, true) => {
                    self.torque_off(now);
                    return;
                }
                _ => {}
            }
        }
        self.set(r, value);
        if !self.torque_enabled() {
            return;
        }
        let mode = self.get(&xm430::OPERATING_MODE) as u8;
        let is_position = matches!(
            mode,
            operating_mode::POSITION
                | operating_mode::EXTENDED_POSITION
                | operating_mode::CURRENT_BASED_POSITION
        );
        if r.address == xm430::GOAL_POSITION.address && is_position {
            let k = self.motion.at(now);
            self.motion.push(Motion::plan(
                now,
                k.position,
                k.velocity,
                value as f64,
                self.position_profile(),
            ));
        } else if r.address == xm430::GOAL_VELOCITY.address && mode == operating_mode::VELOCITY {
            let k = self.motion.at(now);
            let a = self.get(&xm430::PROFILE_ACCELERATION);
            let spec = ProfileSpec::Spin {
                v_goal: value as f64 * PULSES_S_PER_VELOCITY_UNIT,
                a_max: (a > 0).then_some(a as f64 * PULSES_S2_PER_ACCELERATION_UNIT),
            };
            self.motion
                .push(Motion::plan(now, k.position, k.velocity, f64::NAN, spec));
        }
    }

    /// The profile Profile Velocity/Acceleration and Drive Mode select. Profile Velocity 0
    /// ("infinite") is capped at the Velocity Limit, as the motor's speed caps it.
    fn position_profile(&self) -> ProfileSpec {
        let pv = self.get(&xm430::PROFILE_VELOCITY) as f64;
        let pa = self.get(&xm430::PROFILE_ACCELERATION) as f64;
        let time_based = self.get(&xm430::DRIVE_MODE) as u8 & xm430::DRIVE_MODE_TIME_BASED != 0;
        if time_based && pv > 0.0 {
            return ProfileSpec::Time {
                total_s: pv / 1000.0,
                accel_s: pa / 1000.0,
            };
        }
        let v = if pv > 0.0 {
            pv
        } else {
            self.get(&xm430::VELOCITY_LIMIT) as f64
        };
        ProfileSpec::Velocity {
            v_max: v * PULSES_S_PER_VELOCITY_UNIT,
            a_max: (pa > 0.0 && !time_based).then_some(pa * PULSES_S2_PER_ACCELERATION_UNIT),
        }
    }

    /// Reg Write: checked now, applied at Action.
    pub fn reg_write(&mut self, address: u16, data: &[u8]) -> Result<(), ErrorCode> {
        self.check_write(address, data)?;
        self.registered = Some((address, data.to_vec()));
        Ok(())
    }

    /// Action: applies the registered write.
    pub fn action(&mut self, now: f64) -> Result<(), ErrorCode> {
        let (address, data) = self.registered.take().ok_or(ErrorCode::Instruction)?;
        self.write(address, &data, now)
    }

    /// Reboot: RAM back to its defaults (hardware error cleared, torque off), EEPROM kept,
    /// the shaft where it is.
    pub fn reboot(&mut self, now: f64) {
        let p = self.motion.at(now).position;
        for r in xm430::TABLE.iter().filter(|r| r.area == Area::Ram) {
            self.set(r, r.default);
        }
        self.registered = None;
        self.motion.push(Motion::hold(now, p));
        self.set(&xm430::GOAL_POSITION, p.round() as i64);
        self.advance(now);
    }

    /// Factory Reset, keeping the ID and/or baud as asked.
    pub fn factory_reset(&mut self, keep_id: bool, keep_baud: bool, now: f64) {
        let (id, baud) = (self.id(), self.baud_code());
        for r in xm430::TABLE {
            self.set(r, r.default);
        }
        if keep_id {
            self.set(&xm430::ID, i64::from(id));
        }
        if keep_baud {
            self.set(&xm430::BAUD_RATE, i64::from(baud));
        }
        self.reboot(now);
    }

    /// Clear: multi-turn position back into one turn; refused while moving.
    pub fn clear_multi_turn(&mut self, now: f64) -> Result<(), ErrorCode> {
        self.advance(now);
        if self.motion.motion_at(now).is_running(now) {
            return Err(ErrorCode::ResultFail);
        }
        let p = self
            .motion
            .at(now)
            .position
            .rem_euclid(xm430::PULSES_PER_REV);
        self.motion.push(Motion::hold(now, p));
        self.refresh(now);
        Ok(())
    }

    /// Control Table Backup: store or restore (torque must be off).
    pub fn backup(&mut self, restore: bool, now: f64) -> Result<(), ErrorCode> {
        if self.torque_enabled() {
            return Err(ErrorCode::Access);
        }
        if restore {
            let saved = self.backup.ok_or(ErrorCode::ResultFail)?;
            self.table = saved;
            self.advance(now);
        } else {
            self.backup = Some(self.table);
            self.set(&xm430::BACKUP_READY, 1);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn servo() -> MockServo {
        MockServo::new(11, 3, 0.0)
    }

    fn write_u32(s: &mut MockServo, r: &Register, v: i64, t: f64) -> Result<(), ErrorCode> {
        s.write(r.address, &r.encode(v), t)
    }

    #[test]
    fn eeprom_is_locked_while_torque_is_on() {
        let mut s = servo();
        assert_eq!(s.write(xm430::RETURN_DELAY_TIME.address, &[0], 0.0), Ok(()));
        s.write(xm430::TORQUE_ENABLE.address, &[1], 0.0).unwrap();
        assert_eq!(
            s.write(xm430::OPERATING_MODE.address, &[4], 0.0),
            Err(ErrorCode::Access)
        );
        assert_eq!(s.get(&xm430::OPERATING_MODE), 3);
    }

    #[test]
    fn access_range_limit_and_length_errors() {
        let mut s = servo();
        assert_eq!(
            s.write(xm430::PRESENT_POSITION.address, &[0; 4], 0.0),
            Err(ErrorCode::Access)
        );
        assert_eq!(
            s.write(14, &[0], 0.0),
            Err(ErrorCode::Access),
            "undefined address"
        );
        assert_eq!(
            s.write(xm430::RETURN_DELAY_TIME.address, &[255], 0.0),
            Err(ErrorCode::DataRange)
        );
        assert_eq!(
            s.write(xm430::OPERATING_MODE.address, &[2], 0.0),
            Err(ErrorCode::DataRange)
        );
        assert_eq!(
            write_u32(&mut s, &xm430::GOAL_POSITION, 5000, 0.0),
            Err(ErrorCode::DataLimit)
        );
        assert_eq!(
            s.write(xm430::GOAL_POSITION.address, &[0, 8], 0.0),
            Err(ErrorCode::DataLength)
        );
        assert_eq!(
            s.write(xm430::GOAL_POSITION.address + 1, &[0], 0.0),
            Err(ErrorCode::DataLength)
        );
        assert_eq!(s.read(140, 10, 0.0), Err(ErrorCode::Access));
        // The gap at 66-67: read as 0, or refused by a strict servo; the registers either
        // side of it read either way.
        let (shutdown, block) = (xm430::SHUTDOWN.address, 8);
        assert_eq!(
            s.read(shutdown, block, 0.0).map(|d| d[3..5].to_vec()),
            Ok(vec![0, 0])
        );
        s.faults.strict_reads = true;
        assert_eq!(s.read(shutdown, block, 0.0), Err(ErrorCode::Access));
        assert_eq!(s.read(66, 1, 0.0), Err(ErrorCode::Access));
        assert_eq!(s.read(shutdown, 3, 0.0), Ok(vec![0x34, 0, 0]));
        assert_eq!(
            s.read(xm430::STATUS_RETURN_LEVEL.address, 3, 0.0),
            Ok(vec![2, 0, 0])
        );
        // All or nothing: a good Velocity I Gain and a bad Velocity P Gain in one write.
        assert_eq!(
            s.write(xm430::VELOCITY_I_GAIN.address, &[0, 0, 0xFF, 0xFF], 0.0),
            Err(ErrorCode::DataRange)
        );
        assert_eq!(s.get(&xm430::VELOCITY_I_GAIN), 1920);
    }

    #[test]
    fn goal_position_moves_the_shaft_along_the_profile() {
        let mut s = servo();
        write_u32(&mut s, &xm430::PROFILE_VELOCITY, 100, 0.0).unwrap();
        write_u32(&mut s, &xm430::PROFILE_ACCELERATION, 50, 0.0).unwrap();
        s.write(xm430::TORQUE_ENABLE.address, &[1], 0.0).unwrap();
        write_u32(&mut s, &xm430::GOAL_POSITION, 3072, 0.0).unwrap();
        s.advance(0.128);
        // At the end of the acceleration phase (64·PV/PA ms) the velocity is PV.
        assert!((s.get(&xm430::PRESENT_VELOCITY) - 100).abs() <= 1);
        assert_eq!(s.get(&xm430::MOVING), 1);
        assert_eq!(s.get(&xm430::MOVING_STATUS) >> 4, 3, "trapezoidal");
        s.advance(10.0);
        assert_eq!(s.get(&xm430::PRESENT_POSITION), 3072);
        assert_eq!(s.get(&xm430::MOVING), 0);
        assert_eq!(s.get(&xm430::MOVING_STATUS) & 1, 1, "in position");
        assert!((s.present_position_rad() - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }

    #[test]
    fn time_based_profile_arrives_after_profile_velocity_ms() {
        let mut s = servo();
        s.write(xm430::DRIVE_MODE.address, &[4], 0.0).unwrap();
        write_u32(&mut s, &xm430::PROFILE_VELOCITY, 500, 0.0).unwrap();
        write_u32(&mut s, &xm430::PROFILE_ACCELERATION, 100, 0.0).unwrap();
        s.write(xm430::TORQUE_ENABLE.address, &[1], 1.0).unwrap();
        write_u32(&mut s, &xm430::GOAL_POSITION, 1024, 1.0).unwrap();
        s.advance(1.499);
        assert_eq!(s.get(&xm430::MOVING), 1);
        assert!(
            s.present_acceleration_rad_s2() > 0.0,
            "decelerating a negative move"
        );
        s.advance(1.5);
        assert_eq!(s.get(&xm430::PRESENT_POSITION), 1024);
    }

    #[test]
    fn goals_without_torque_do_not_move() {
        let mut s = servo();
        write_u32(&mut s, &xm430::GOAL_POSITION, 3000, 0.0).unwrap();
        s.advance(5.0);
        assert_eq!(s.get(&xm430::PRESENT_POSITION), 2048);
    }

    /// Each bit as the factory Shutdown (0x34) treats it: overheating, electrical shock and
    /// overload turn the torque off; the input voltage and the encoder leave it on. Only the
    /// bits kept torque for can be cleared short of a Reboot.
    #[test]
    fn each_hardware_error_bit_under_the_factory_shutdown() {
        use xm430::hardware_error::*;
        for (bit, torque_stays) in [
            (INPUT_VOLTAGE, true),
            (OVERHEATING, false),
            (ENCODER, true),
            (ELECTRICAL_SHOCK, false),
            (OVERLOAD, false),
        ] {
            let mut s = servo();
            s.write(xm430::TORQUE_ENABLE.address, &[1], 0.0).unwrap();
            s.inject_hardware_error(bit);
            assert_eq!(s.torque_enabled(), torque_stays, "bit 0x{bit:02x}");
            // Torque on again: taken only where the servo did not shut down.
            s.write(xm430::TORQUE_ENABLE.address, &[0], 0.0).unwrap();
            s.write(xm430::TORQUE_ENABLE.address, &[1], 0.0).unwrap();
            assert_eq!(
                s.torque_enabled(),
                torque_stays,
                "bit 0x{bit:02x}, torque on"
            );
            assert!(s.alert() && s.hardware_error() == bit);
            s.clear_hardware_error(bit);
            assert_eq!(s.alert(), !torque_stays, "bit 0x{bit:02x} cleared");
        }
    }

    #[test]
    fn overload_drops_torque_until_reboot() {
        let mut s = servo();
        s.write(xm430::TORQUE_ENABLE.address, &[1], 0.0).unwrap();
        write_u32(&mut s, &xm430::GOAL_POSITION, 3000, 0.0).unwrap();
        s.advance(0.1);
        s.inject_hardware_error(xm430::hardware_error::OVERLOAD);
        assert!(!s.torque_enabled() && s.alert());
        let stopped = s.get(&xm430::PRESENT_POSITION);
        s.write(xm430::TORQUE_ENABLE.address, &[1], 0.2).unwrap();
        assert!(!s.torque_enabled(), "torque stays off");
        s.advance(3.0);
        assert_eq!(s.get(&xm430::PRESENT_POSITION), stopped);
        s.reboot(3.0);
        assert!(!s.alert());
        s.write(xm430::TORQUE_ENABLE.address, &[1], 3.1).unwrap();
        assert!(s.torque_enabled());
        assert_eq!(
            s.get(&xm430::GOAL_POSITION),
            stopped,
            "torque on holds the present position"
        );
    }

    #[test]
    fn reg_write_waits_for_action() {
        let mut s = servo();
        assert_eq!(s.action(0.0), Err(ErrorCode::Instruction));
        s.reg_write(xm430::LED.address, &[1]).unwrap();
        s.advance(0.0);
        assert_eq!(s.get(&xm430::REGISTERED_INSTRUCTION), 1);
        assert_eq!(s.get(&xm430::LED), 0);
        s.action(0.0).unwrap();
        assert_eq!(s.get(&xm430::LED), 1);
    }
}
