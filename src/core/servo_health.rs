//! What a joint servo's own registers say about it, and what the daemon makes of it: pure.
//!
//! The status packet's Alert bit says only that some hardware error stands, and a servo that
//! rebooted (a dip of its supply) shows nothing in the registers the cycle reads: its torque is
//! off, its Hardware Error Status cleared, and it answers as before. A real joint with its torque
//! off is back-driven by the arm's weight through the gearbox, but one at rest near its goal, or
//! one whose load is small, stays close to it, so position error is no prompt sign. So the
//! daemon reads Shutdown (63), Torque Enable (64) and Hardware Error Status (70) itself
//! ([`HEALTH_READ_PERIOD_S`]), and [`judge`] turns one servo's three into what the daemon does.
//!
//! The XM430 turns its torque off for the error bits its Shutdown register selects (default
//! 0x34: overheating, electrical shock, overload), and only a Reboot gives it back: that joint
//! no longer holds, a fault. An input-voltage alarm is not in the default Shutdown: the servo
//! keeps its torque, and on a vehicle whose battery sags under load (a 4S pack under a climb)
//! the alarm comes and goes while the arm still does its work; dropping the swing for it would
//! step the arm's torque off the autopilot's rate integrators. So it is a warning, while the
//! torque stays on. An encoder fault leaves the torque on too, but the position the servo
//! reports and holds to can no longer be trusted: a fault. A bit the user has taken out of
//! Shutdown (the servo keeps its torque for it) is warned of, like the voltage.

use dynamixel::xm430::hardware_error;

/// How often the daemon reads each joint servo's [`ServoHealth`], s (a period after the last
/// answer), and at the next cycle after a reading with the Alert bit newly set. The read goes
/// after the cycle's position read, only in the gap before the next cycle's (by three
/// quarters of a cycle period, by the bus's timing), so it never holds positions back; a bus
/// too slow for the gap gets it anyway once two periods overdue. So a servo that rebooted is
/// noticed within this and a cycle or two, three periods at worst. At 1 Mbaud a Fast Sync
/// Read of the 8 bytes from four servos is 74 bytes on the wire, about 0.74 ms: 0.7 % of the
/// bus at this period (servos that refuse that block are read in two, 0.92 ms, 0.9 %:
/// [`crate::daemon::servo_pipeline::HealthForm`]).
pub const HEALTH_READ_PERIOD_S: f64 = 0.1;

/// One servo's Shutdown, Torque Enable and Hardware Error Status registers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoHealth {
    /// The error bits the servo turns its torque off for.
    pub shutdown: u8,
    pub torque_enabled: bool,
    pub hardware_error: u8,
}

impl ServoHealth {
    /// A servo as set up and well: the factory Shutdown, torque on, no error (what a driver
    /// without real servos, such as the replay, answers).
    pub const WELL: ServoHealth = ServoHealth {
        shutdown: dynamixel::xm430::SHUTDOWN.default as u8,
        torque_enabled: true,
        hardware_error: 0,
    };
}

/// Why a joint servo is a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultCause {
    /// Its torque is off: it shut down on `hardware_error` (non-zero), or, with no error bit,
    /// it rebooted (or someone turned it off).
    TorqueOff { hardware_error: u8 },
    /// Error bits its Shutdown selects: its torque goes off (or has, before this read).
    Shutdown { bits: u8 },
    /// The motor encoder fault: the position it reports and holds to cannot be trusted.
    Encoder,
}

/// What one servo's [`ServoHealth`] makes of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Torque on, no hardware error.
    Healthy,
    /// Torque on with error bits it keeps its torque for (an input-voltage alarm): the swing
    /// goes on, the daemon warns.
    Warning { bits: u8 },
    /// The joint no longer holds, or its position cannot be trusted.
    Fault(FaultCause),
}

/// The rule, bit by bit: torque off is a fault; an error bit in Shutdown is a fault; the
/// encoder bit is a fault; any other bit (input voltage; a bit taken out of Shutdown) is a
/// warning while the torque stays on.
pub fn judge(h: &ServoHealth) -> Verdict {
    let bits = h.hardware_error;
    if !h.torque_enabled {
        Verdict::Fault(FaultCause::TorqueOff {
            hardware_error: bits,
        })
    } else if bits & h.shutdown != 0 {
        Verdict::Fault(FaultCause::Shutdown {
            bits: bits & h.shutdown,
        })
    } else if bits & hardware_error::ENCODER != 0 {
        Verdict::Fault(FaultCause::Encoder)
    } else if bits != 0 {
        Verdict::Warning { bits }
    } else {
        Verdict::Healthy
    }
}

impl FaultCause {
    /// The reason the STATUSTEXT gives after "servo N ", short enough for 50 characters
    /// behind "AADC: active -> fault: ".
    pub fn describe(&self) -> String {
        match *self {
            FaultCause::TorqueOff { hardware_error: 0 } => "torque off".to_string(),
            FaultCause::TorqueOff { hardware_error } => {
                format!("off: {}", hardware_error::short(hardware_error))
            }
            FaultCause::Shutdown { bits } => hardware_error::short(bits),
            FaultCause::Encoder => hardware_error::short(hardware_error::ENCODER),
        }
    }
}

impl FaultCause {
    /// The error bits behind it (0: a torque off with none, a reboot).
    pub fn bits(&self) -> u8 {
        match *self {
            FaultCause::TorqueOff { hardware_error } => hardware_error,
            FaultCause::Shutdown { bits } => bits,
            FaultCause::Encoder => hardware_error::ENCODER,
        }
    }

    /// What it is in full words, for a log line or `aadc doctor`, with any other bits of the
    /// servo's `hardware_error` named after it.
    pub fn explain(&self, hardware_error: u8) -> String {
        let cause = match *self {
            FaultCause::TorqueOff { hardware_error: 0 } => {
                "its torque is off with no error bit (it rebooted, or was turned off)".to_string()
            }
            FaultCause::TorqueOff { hardware_error } => format!(
                "it has shut its torque off on 0x{hardware_error:02x}: {}",
                hardware_error::describe(hardware_error)
            ),
            FaultCause::Shutdown { bits } => format!(
                "0x{bits:02x}: {}, which its Shutdown register turns the torque off for",
                hardware_error::describe(bits)
            ),
            FaultCause::Encoder => format!(
                "0x{:02x}: {}: the position it reports and holds to cannot be trusted",
                hardware_error::ENCODER,
                hardware_error::describe(hardware_error::ENCODER)
            ),
        };
        match hardware_error & !self.bits() {
            0 => cause,
            rest => format!(
                "{cause}; also 0x{rest:02x}: {}",
                hardware_error::describe(rest)
            ),
        }
    }
}

/// What to do about a fault of servo `id`: its error bits stand until a Reboot.
pub fn fault_fix(id: u8) -> String {
    format!(
        "remove the cause (12 V supply, let it cool, free the joint), then reboot it: \
         `aadc servo reboot {id}` or power-cycle"
    )
}

/// What a [`Verdict::Warning`]'s bits mean and what to check: the input voltage is the
/// supply (a battery sagging under load, a weak BEC); another bit is one taken out of
/// Shutdown, which the servo keeps its torque for.
pub fn warning_meaning(bits: u8) -> String {
    let mut parts = Vec::new();
    if bits & hardware_error::INPUT_VOLTAGE != 0 {
        parts.push(
            "input voltage out of range: the servo supply sags (or is too high): check the \
             battery and the servos' 12 V BEC"
                .to_string(),
        );
    }
    let rest = bits & !hardware_error::INPUT_VOLTAGE;
    if rest != 0 {
        parts.push(format!(
            "{}: not in its Shutdown register, so the servo keeps its torque for it",
            hardware_error::describe(rest)
        ));
    }
    parts.join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use hardware_error::{ELECTRICAL_SHOCK, ENCODER, INPUT_VOLTAGE, OVERHEATING, OVERLOAD};

    /// The XM430's factory Shutdown (the control table's default, 0x34).
    const FACTORY: u8 = 0x34;

    fn health(shutdown: u8, torque_enabled: bool, hardware_error: u8) -> ServoHealth {
        ServoHealth {
            shutdown,
            torque_enabled,
            hardware_error,
        }
    }

    #[test]
    fn the_factory_shutdown_is_overheating_shock_and_overload() {
        assert_eq!(
            FACTORY,
            OVERHEATING | ELECTRICAL_SHOCK | OVERLOAD,
            "the reference's default"
        );
        assert_eq!(
            i64::from(FACTORY),
            dynamixel::xm430::SHUTDOWN.default,
            "the register table's default"
        );
    }

    /// Every bit alone, under the factory Shutdown and with none selected, torque on and off.
    #[test]
    fn each_bit_under_each_shutdown_with_the_torque_on_and_off() {
        use FaultCause::*;
        use Verdict::*;
        let rows: [(u8, u8, bool, Verdict); 14] = [
            (FACTORY, 0, true, Healthy),
            (
                FACTORY,
                INPUT_VOLTAGE,
                true,
                Warning {
                    bits: INPUT_VOLTAGE,
                },
            ),
            (
                FACTORY,
                OVERHEATING,
                true,
                Fault(Shutdown { bits: OVERHEATING }),
            ),
            (FACTORY, ENCODER, true, Fault(Encoder)),
            (
                FACTORY,
                ELECTRICAL_SHOCK,
                true,
                Fault(Shutdown {
                    bits: ELECTRICAL_SHOCK,
                }),
            ),
            (FACTORY, OVERLOAD, true, Fault(Shutdown { bits: OVERLOAD })),
            // The servo shut down before the read: its torque is already off.
            (
                FACTORY,
                OVERLOAD,
                false,
                Fault(TorqueOff {
                    hardware_error: OVERLOAD,
                }),
            ),
            // A voltage alarm with the torque gone is a joint that does not hold.
            (
                FACTORY,
                INPUT_VOLTAGE,
                false,
                Fault(TorqueOff {
                    hardware_error: INPUT_VOLTAGE,
                }),
            ),
            // Rebooted: torque off, no error left.
            (FACTORY, 0, false, Fault(TorqueOff { hardware_error: 0 })),
            // A Shutdown that selects the voltage: the servo drops its torque for it.
            (
                INPUT_VOLTAGE,
                INPUT_VOLTAGE,
                true,
                Fault(Shutdown {
                    bits: INPUT_VOLTAGE,
                }),
            ),
            // Bits taken out of Shutdown: the servo holds, the daemon warns.
            (0, OVERLOAD, true, Warning { bits: OVERLOAD }),
            (0, OVERHEATING, true, Warning { bits: OVERHEATING }),
            // The encoder is a fault whatever Shutdown says.
            (0, ENCODER, true, Fault(Encoder)),
            // Two bits, one of them shut down for: a fault on that one.
            (
                FACTORY,
                INPUT_VOLTAGE | OVERLOAD,
                true,
                Fault(Shutdown { bits: OVERLOAD }),
            ),
        ];
        for (shutdown, bits, torque, want) in rows {
            assert_eq!(
                judge(&health(shutdown, torque, bits)),
                want,
                "Shutdown 0x{shutdown:02x}, error 0x{bits:02x}, torque {torque}"
            );
        }
    }

    #[test]
    fn the_causes_name_the_bits() {
        let text = |h| match judge(&h) {
            Verdict::Fault(c) => c.describe(),
            v => panic!("{v:?}"),
        };
        assert_eq!(text(health(FACTORY, false, 0)), "torque off");
        assert_eq!(
            text(health(FACTORY, true, OVERLOAD | OVERHEATING)),
            "overheat+overload"
        );
        assert_eq!(text(health(FACTORY, false, OVERLOAD)), "off: overload");
        assert_eq!(text(health(FACTORY, true, ENCODER)), "encoder");
    }

    #[test]
    fn the_long_words_name_the_bits_and_the_warnings_say_what_to_check() {
        let cause = |h| match judge(&h) {
            Verdict::Fault(c) => c,
            v => panic!("{v:?}"),
        };
        let overload = cause(health(FACTORY, true, OVERLOAD | INPUT_VOLTAGE));
        assert_eq!(overload.bits(), OVERLOAD);
        let text = overload.explain(OVERLOAD | INPUT_VOLTAGE);
        assert!(
            text.starts_with("0x20: overload")
                && text.ends_with("also 0x01: input voltage out of range"),
            "{text}"
        );
        assert!(!overload.explain(OVERLOAD).contains("also"));
        let rebooted = cause(health(FACTORY, false, 0));
        assert_eq!(rebooted.bits(), 0);
        assert!(rebooted.explain(0).contains("rebooted"));
        assert_eq!(cause(health(0, true, ENCODER)).bits(), ENCODER);
        assert!(fault_fix(12).contains("aadc servo reboot 12"));
        assert!(warning_meaning(INPUT_VOLTAGE).contains("battery"));
        let both = warning_meaning(INPUT_VOLTAGE | OVERHEATING);
        assert!(
            both.contains("battery") && both.contains("overheating"),
            "{both}"
        );
        assert!(!warning_meaning(OVERLOAD).contains("battery"));
    }
}
