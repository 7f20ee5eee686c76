//! The servo bus: the adapter's latency timer, and each configured servo's presence, model,
//! baud, Return Delay Time and hardware error bits. The bits are judged by the daemon's own
//! rule ([`servo_health::judge`]) as the daemon will once its start-up turns the torque on
//! (the doctor runs with the daemon stopped, the torque often off): a fault is a problem, a
//! warning (an input-voltage alarm) is a note, the swing running with it.

use super::Expectations;
use crate::cli::doctor::findings::{Finding, Topic};
use crate::cli::doctor::observations::{AdapterLatency, BusObservation, ServoFound, ServoState};
use crate::core::servo_health::{self, ServoHealth, Verdict};

pub fn check(expect: &Expectations, bus: &BusObservation) -> Vec<Finding> {
    let (path, adapter, servos) = match bus {
        BusObservation::CouldNotOpen { path, error } => {
            return vec![Finding::problem(
                Topic::Bus,
                format!("cannot open {path}: {error}"),
                "check that the U2D2 is plugged in (ls -l /dev/u2d2; dmesg | grep -i ftdi), that \
                 deploy/99-aadc-u2d2.rules is installed, that this user is in the dialout group, \
                 and that the daemon is not holding the port (systemctl stop aadc)",
            )];
        }
        BusObservation::Probed {
            path,
            adapter,
            servos,
        } => (path, adapter, servos),
    };
    let mut findings = vec![check_adapter(path, adapter)];
    for &id in &expect.servo_ids {
        let found = servos.iter().find(|(i, _)| *i == id).map(|(_, f)| f);
        findings.extend(check_servo(expect, id, found));
    }
    findings
}

fn check_adapter(path: &str, adapter: &AdapterLatency) -> Finding {
    match adapter {
        AdapterLatency::NotFtdi => Finding::ok(
            Topic::Adapter,
            format!("{path} is not an FTDI adapter: no latency timer to set"),
        ),
        AdapterLatency::Ftdi { latency_timer_ms } if *latency_timer_ms <= 1 => Finding::ok(
            Topic::Adapter,
            format!("{path}: FTDI latency timer {latency_timer_ms} ms"),
        ),
        AdapterLatency::Ftdi { latency_timer_ms } => Finding::problem(
            Topic::Adapter,
            format!(
                "{path}: the FTDI latency timer is {latency_timer_ms} ms, so every servo reply waits up to that long"
            ),
            "install deploy/99-aadc-u2d2.rules and re-plug the U2D2, or for now: \
             echo 1 | sudo tee /sys/bus/usb-serial/devices/ttyUSB0/latency_timer (your ttyUSBn)",
        ),
    }
}

/// What the probe found of one configured servo: one finding, or, for a servo that answered,
/// every finding its registers give ([`check_state`]).
fn check_servo(expect: &Expectations, id: u8, found: Option<&ServoFound>) -> Vec<Finding> {
    let topic = Topic::Servo(id);
    let finding = match found.unwrap_or(&ServoFound::Silent) {
        ServoFound::Silent => Finding::problem(
            topic,
            format!("ID {id} does not answer at {} baud", expect.servo_baud),
            "check the servos' 12 V supply (U2D2 power hub switched on), the daisy-chain cables, \
             and the ID (`aadc servo scan` lists what answers)",
        ),
        ServoFound::AtOtherBaud(baud) => Finding::problem(
            topic,
            format!(
                "ID {id} answers at {baud} baud, not at the configured {}",
                expect.servo_baud
            ),
            match dynamixel::xm430::code_of_baud(expect.servo_baud) {
                Some(code) => format!(
                    "set its Baud Rate register to the configured baud (torque off, on the bench): \
                     `aadc servo --baud {baud} write {id} baud_rate {code}`, or set servos.baud = {baud}"
                ),
                None => format!("set servos.baud = {baud}, or the servo's Baud Rate register"),
            },
        ),
        ServoFound::ReadFailed(error) => Finding::problem(
            topic,
            format!("ID {id} answered a ping but reading its registers failed: {error}"),
            "check the bus wiring and termination; two servos with the same ID corrupt each other's replies",
        ),
        ServoFound::Answered(state) => return check_state(expect, id, state),
    };
    vec![finding]
}

/// A servo that answered: another model is the one finding (its registers mean other things);
/// otherwise every one of a fault, a Return Delay Time that slows the reads, and a warning is
/// its own finding, so fixing the first does not uncover the next only on the next run.
fn check_state(expect: &Expectations, id: u8, s: &ServoState) -> Vec<Finding> {
    let topic = Topic::Servo(id);
    if s.model_number != expect.servo_model_number {
        return vec![Finding::problem(
            topic,
            format!(
                "ID {id} is model {}, the configuration expects {}",
                s.model_number, expect.servo_model_number
            ),
            "the arm's model (mass, limits, units) is for the XM430-W350 (model 1020): fit that \
             servo, or give the servo at this ID another ID",
        )];
    }
    let mut findings = Vec::new();
    let verdict = servo_health::judge(&ServoHealth {
        shutdown: s.shutdown,
        torque_enabled: true,
        hardware_error: s.hardware_error,
    });
    if let Verdict::Fault(cause) = verdict {
        findings.push(Finding::problem(
            topic,
            format!(
                "ID {id} reports a hardware error: {}",
                cause.explain(s.hardware_error)
            ),
            servo_health::fault_fix(id),
        ));
    }
    if s.return_delay_raw != 0 {
        findings.push(Finding::problem(
            topic,
            format!(
                "ID {id} has Return Delay Time {} µs; every read of the arm waits that long per servo",
                2 * u32::from(s.return_delay_raw)
            ),
            "`aadc servo setup` writes the configured settings (Return Delay Time 0, address 9)",
        ));
    }
    if let Verdict::Warning { bits } = verdict {
        findings.push(Finding::note(
            topic,
            format!(
                "ID {id} reports 0x{bits:02x} ({}), a warning: the servo keeps its torque for \
                 it and the swing will run",
                dynamixel::xm430::hardware_error::describe(bits)
            ),
            servo_health::warning_meaning(bits),
        ));
    }
    if findings.is_empty() {
        findings.push(Finding::ok(
            topic,
            format!(
                "ID {id}: model {}, firmware {}, Return Delay Time 0, no errors",
                s.model_number, s.firmware
            ),
        ));
    }
    findings
}

#[cfg(test)]
mod tests {
    use super::super::fixtures;
    use super::*;
    use crate::cli::doctor::findings::Severity;

    fn with_servo(id: u8, found: ServoFound) -> Vec<Finding> {
        let mut seen = fixtures::healthy();
        if let BusObservation::Probed { servos, .. } = &mut seen.bus {
            servos.iter_mut().find(|(i, _)| *i == id).unwrap().1 = found;
        }
        check(&fixtures::expectations(), &seen.bus)
    }

    fn the_problem(f: &[Finding]) -> &Finding {
        let p: Vec<_> = f
            .iter()
            .filter(|f| f.severity == Severity::Problem)
            .collect();
        assert_eq!(p.len(), 1, "{f:#?}");
        p[0]
    }

    fn state(model_number: u16, return_delay_raw: u8, hardware_error: u8) -> ServoFound {
        ServoFound::Answered(ServoState {
            model_number,
            firmware: 48,
            return_delay_raw,
            shutdown: 0x34,
            hardware_error,
        })
    }

    #[test]
    fn each_servo_fault_is_found_on_its_id() {
        let p = the_problem(&with_servo(13, state(1020, 250, 0))).clone();
        assert_eq!(p.topic, Topic::Servo(13));
        assert!(p.what.contains("500 µs"), "{}", p.what);

        let p = the_problem(&with_servo(11, state(1060, 0, 0))).clone();
        assert!(p.what.contains("model 1060"), "{}", p.what);

        let p = the_problem(&with_servo(15, state(1020, 0, 0b10_0001))).clone();
        assert!(
            p.what.contains("input voltage") && p.what.contains("overload"),
            "{}",
            p.what
        );
        assert!(p.fix.contains("aadc servo reboot 15"), "{}", p.fix);

        // The encoder leaves the torque on but is a fault by the daemon's rule too.
        let p = the_problem(&with_servo(14, state(1020, 0, 0b1000))).clone();
        assert!(p.what.contains("encoder"), "{}", p.what);
        assert!(p.fix.contains("aadc servo reboot 14"), "{}", p.fix);

        let p = the_problem(&with_servo(12, ServoFound::AtOtherBaud(57_600))).clone();
        assert!(p.what.contains("57600"), "{}", p.what);
        // Baud Rate code 3 is 1 Mbps.
        assert!(
            p.fix
                .contains("aadc servo --baud 57600 write 12 baud_rate 3"),
            "{}",
            p.fix
        );

        let p = the_problem(&with_servo(14, ServoFound::Silent)).clone();
        assert!(p.fix.contains("12 V"), "{}", p.fix);
    }

    /// An input-voltage alarm alone is a note, not a problem: the daemon swings on with it. The
    /// same bit under a Shutdown that selects it is a problem (the servo drops its torque).
    #[test]
    fn an_input_voltage_alarm_is_a_note_that_says_the_swing_runs_and_what_to_check() {
        let f = with_servo(12, state(1020, 0, 0b1));
        assert!(f.iter().all(|f| f.severity != Severity::Problem), "{f:#?}");
        let note = f.iter().find(|f| f.topic == Topic::Servo(12)).unwrap();
        assert_eq!(note.severity, Severity::Note);
        assert!(
            note.what.contains("input voltage") && note.what.contains("swing will run"),
            "{}",
            note.what
        );
        assert!(note.fix.contains("battery"), "{}", note.fix);
        // A Return Delay Time problem and the note are both said.
        let f = with_servo(12, state(1020, 250, 0b1));
        assert!(the_problem(&f).what.contains("500 µs"), "{f:#?}");
        assert!(
            f.iter().any(|f| f.severity == Severity::Note
                && f.topic == Topic::Servo(12)
                && f.what.contains("input voltage")),
            "{f:#?}"
        );

        let strict = ServoFound::Answered(ServoState {
            model_number: 1020,
            firmware: 48,
            return_delay_raw: 0,
            shutdown: 0x35,
            hardware_error: 0b1,
        });
        let p = the_problem(&with_servo(12, strict)).clone();
        assert!(
            p.what.contains("input voltage") && p.what.contains("Shutdown"),
            "{}",
            p.what
        );
    }

    /// Each of a servo's findings is its own: a fault does not hide a slow Return Delay Time,
    /// nor either of them the voltage warning, and an otherwise sound servo has one "ok".
    #[test]
    fn every_finding_of_one_servo_is_said() {
        let f = with_servo(13, state(1020, 250, 0b10_0001));
        let of_13: Vec<_> = f.iter().filter(|f| f.topic == Topic::Servo(13)).collect();
        assert_eq!(of_13.len(), 2, "{f:#?}");
        assert!(of_13.iter().all(|f| f.severity == Severity::Problem));
        assert!(of_13[0].what.contains("overload"), "{f:#?}");
        assert!(of_13[1].what.contains("500 µs"), "{f:#?}");

        let f = with_servo(13, state(1020, 0, 0));
        let of_13: Vec<_> = f.iter().filter(|f| f.topic == Topic::Servo(13)).collect();
        assert_eq!(of_13.len(), 1, "{f:#?}");
        assert_eq!(of_13[0].severity, Severity::Ok);
    }

    #[test]
    fn a_servo_not_probed_counts_as_silent() {
        let mut seen = fixtures::healthy();
        if let BusObservation::Probed { servos, .. } = &mut seen.bus {
            servos.retain(|(id, _)| *id != 12);
        }
        let f = check(&fixtures::expectations(), &seen.bus);
        assert_eq!(the_problem(&f).topic, Topic::Servo(12));
    }

    #[test]
    fn latency_timer_above_one_ms_is_a_problem_and_a_pty_is_not() {
        let mut seen = fixtures::healthy();
        if let BusObservation::Probed { adapter, .. } = &mut seen.bus {
            *adapter = AdapterLatency::Ftdi {
                latency_timer_ms: 16,
            };
        }
        let f = check(&fixtures::expectations(), &seen.bus);
        assert_eq!(the_problem(&f).topic, Topic::Adapter);
        if let BusObservation::Probed { adapter, .. } = &mut seen.bus {
            *adapter = AdapterLatency::NotFtdi;
        }
        let f = check(&fixtures::expectations(), &seen.bus);
        assert!(f.iter().all(|f| f.severity == Severity::Ok));
    }
}
