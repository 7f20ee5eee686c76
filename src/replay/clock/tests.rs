use mavlink::dialects::ardupilotmega::{ATTITUDE_DATA, HEARTBEAT_DATA};
use mavlink::{MavHeader, MavlinkVersion};

use super::*;

const T0_US: u64 = 1_700_000_000_000_000;

/// The autopilot's ATTITUDE at `boot_ms`, arriving at `arrival_us` after T0, and a ground
/// station's heartbeat after each.
fn flight(points: &[(u64, u32)]) -> Vec<Frame> {
    let mut frames = Vec::new();
    for (k, &(arrival_us, boot_ms)) in points.iter().enumerate() {
        let frame = |system: u32, component: u8, message: MavMessage, dt_us: u64| Frame {
            unix_us: T0_US + arrival_us + dt_us,
            offset: 100 * (2 * k + usize::from(dt_us > 0)),
            version: MavlinkVersion::V2,
            header: MavHeader {
                system_id: system,
                component_id: component,
                sequence: 0,
            },
            message,
            signed: false,
        };
        frames.push(frame(
            1,
            1,
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: boot_ms,
                ..Default::default()
            }),
            0,
        ));
        frames.push(frame(
            255,
            190,
            MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
            1000,
        ));
    }
    frames
}

/// 10 Hz for `n` samples from `from` (arrival µs after T0, boot ms).
fn run(n: u64, arrival_us: u64, boot_ms: u32) -> Vec<(u64, u32)> {
    (0..n)
        .map(|k| (arrival_us + 100_000 * k, boot_ms + 100 * k as u32))
        .collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn a_steady_recording_replays_at_its_arrival_times() {
    let c = of(&flight(&run(50, 0, 600_000)));
    assert!(
        c.steps.is_empty() && c.gaps.is_empty() && c.reordered == 0,
        "{c:?}"
    );
    assert!(close(c.times_s[2], 0.1) && close(c.times_s[99], 4.901));
}

#[test]
fn a_clock_set_back_is_taken_out_and_the_flight_goes_on_from_the_last_time() {
    let mut points = run(50, 3_600_000_000, 600_000);
    points.extend(run(50, 5_000_000, 605_000)); // an hour back
    let c = of(&flight(&points));
    assert_eq!(c.steps.len(), 1, "{c:?}");
    assert!((c.steps[0].by_s + 3600.0).abs() < 0.01, "{c:?}");
    assert_eq!(c.steps[0].offset, 100 * 100);
    assert!(c.times_s.windows(2).all(|w| w[1] >= w[0]));
    // After the step, the records keep their spacing.
    assert!(close(c.times_s[104] - c.times_s[102], 0.1));
    assert!(c.gaps.is_empty());
}

#[test]
fn a_clock_set_forward_is_told_from_a_silence_by_the_boot_time() {
    // The arrival clock jumps an hour while the autopilot's boot time runs on.
    let mut points = run(50, 0, 600_000);
    points.extend(run(50, 3_605_000_000, 605_000));
    let c = of(&flight(&points));
    assert_eq!(c.steps.len(), 1, "{c:?}");
    assert!((c.steps[0].by_s - 3600.0).abs() < 0.01, "{c:?}");
    assert!(c.gaps.is_empty(), "{c:?}");
    assert!((c.times_s[100] - 5.0).abs() < 0.01, "{}", c.times_s[100]);
    // A link lost for 30 s: the boot time ran on as long, so it is a silence, replayed.
    let mut points = run(50, 0, 600_000);
    points.extend(run(50, 35_000_000, 635_000));
    let c = of(&flight(&points));
    assert!(c.steps.is_empty(), "{c:?}");
    assert_eq!(c.gaps.len(), 1);
    assert!((c.gaps[0].len_s - 30.1).abs() < 0.01, "{c:?}");
    assert!(close(c.times_s[100], 35.0));
}

#[test]
fn records_written_a_little_out_of_order_are_counted_not_stepped() {
    let mut frames = flight(&run(20, 0, 600_000));
    frames.swap(10, 11); // the heartbeat 1 ms before the attitude it followed
    let c = of(&frames);
    assert!(c.steps.is_empty());
    assert_eq!(c.reordered, 1);
}

#[test]
fn a_step_back_with_no_boot_time_to_tell_goes_on_from_the_time_before() {
    let mut frames = flight(&run(20, 3_600_000_000, 600_000));
    frames.retain(|f| !matches!(f.message, MavMessage::ATTITUDE(_)));
    let k = frames.len() / 2;
    for f in &mut frames[k..] {
        f.unix_us -= 3_600_000_000;
    }
    let c = of(&frames);
    assert_eq!(c.steps.len(), 1, "{c:?}");
    assert!(close(c.times_s[k], c.times_s[k - 1]));
    assert!(close(c.times_s[k + 1] - c.times_s[k], 0.1));
}

#[test]
fn a_boot_time_that_stands_still_tells_nothing_across_a_silence() {
    use mavlink::dialects::ardupilotmega::SYSTEM_TIME_DATA;
    // A lost link of 30 s; the ground station's SYSTEM_TIME (boot time 0, or stuck) is the
    // first boot-timed frame after it.
    let mut points = run(50, 0, 600_000);
    points.extend(run(50, 35_000_000, 635_000));
    let frames = flight(&points);
    let gcs_time = |arrival_us: u64, boot_ms: u32| Frame {
        unix_us: T0_US + arrival_us,
        offset: 0,
        version: MavlinkVersion::V2,
        header: MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        },
        message: MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_boot_ms: boot_ms,
            ..Default::default()
        }),
        signed: false,
    };
    for boot_ms in [0, 7] {
        let mut f = frames.clone();
        // After the last record before the silence, and first after it.
        f.insert(100, gcs_time(35_000_000 - 1, boot_ms));
        f.insert(100, gcs_time(4_950_000, boot_ms));
        let c = of(&f);
        assert!(c.steps.is_empty(), "boot time {boot_ms}: {c:?}");
        assert_eq!(c.gaps.len(), 1, "{c:?}");
    }
}
