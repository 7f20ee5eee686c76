use super::drive::{ArmAssumption, Options, replay};
use super::input::decode;
use super::output::trace_csv;
use super::synth::{self, START_UNIX_US};
use crate::config::Config;
use crate::tlog::encode_record;
use sitl::scenario::Scenario;

/// sim2's shape, shortened: a 2 s pre-roll, then 10 s of roll and pitch sines.
fn scenario() -> Scenario {
    Scenario::from_toml(include_str!("../../tests/scenarios/replay-short.toml")).unwrap()
}

fn recording() -> Vec<u8> {
    let s = scenario();
    synth::record(&s, &Config::default(), s.settle_s + s.duration_s).unwrap()
}

fn options(sets: &[(&str, f32)]) -> Options {
    Options {
        sets: sets.iter().map(|(n, v)| (n.to_string(), *v)).collect(),
        arm: ArmAssumption::Held,
        held_pose: None,
    }
}

/// RMS of the replayed τ̂ (roll, pitch) against the scenario's disturbance over its
/// disturbed part, and the disturbance's RMS.
fn tracking(bytes: &[u8], sets: &[(&str, f32)]) -> (f64, f64, String) {
    let s = scenario();
    let d = decode(bytes, "r.tlog").unwrap();
    let r = replay(&d.frames, &Config::default(), &options(sets), "r.tlog").unwrap();
    // Replay time 0 is the first frame's arrival; scenario time is the vehicle's less the pre-roll.
    let t0_s = (d.frames[0].unix_us - START_UNIX_US) as f64 * 1e-6;
    let (mut err, mut dist, mut n) = (0.0, 0.0, 0.0);
    for row in &r.rows {
        let t = row.record.t_s + t0_s - s.settle_s;
        if !(1.0..=9.0).contains(&t) {
            continue;
        }
        let truth = s.disturbance(t);
        for a in 0..2 {
            err += (row.record.tau_lum[a] - truth[a]).powi(2);
            dist += truth[a].powi(2);
        }
        n += 1.0;
    }
    assert!(n > 500.0, "{n} cycles in the disturbed part");
    ((err / n).sqrt(), (dist / n).sqrt(), trace_csv(&r.rows))
}

#[test]
fn the_replayed_estimate_follows_the_scenarios_disturbance_and_is_deterministic() {
    let bytes = recording();
    let (err, dist, trace) = tracking(&bytes, &[]);
    // The observer's lag at its 8 rad/s bandwidth is most of the error on these sines
    // (amplitude × ω / ω_o ≈ 0.06 N·m each); 0.10 of 0.90 N·m measured.
    assert!(
        err < 0.15 * dist,
        "τ̂ error RMS {err:.4} against disturbance RMS {dist:.4}"
    );
    // The swing ran: solver poses and commanded goals in the trace.
    assert!(trace.lines().any(|l| l.contains(",active,")));
    let (_, _, again) = tracking(&bytes, &[]);
    assert_eq!(trace, again, "same recording, same trace");
    // A slower observer lags more: the parameter reached the core.
    let (slow, _, other) = tracking(&bytes, &[("AADC_ESO_W_R", 1.0), ("AADC_ESO_W_P", 1.0)]);
    assert!(
        slow > 2.0 * err,
        "ω = 1 rad/s: error {slow:.4} against {err:.4}"
    );
    assert_ne!(trace, other);
}

#[test]
fn parameters_are_checked_as_param_set_checks_them() {
    let d = decode(&recording()[..200_000], "r.tlog").unwrap();
    let e = replay(
        &d.frames,
        &Config::default(),
        &options(&[("AADC_ESO_W_P", 500.0)]),
        "r",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("AADC_ESO_W_P=500") && e.contains("out of range [0.5, 200]"),
        "{e}"
    );
    let e = replay(
        &d.frames,
        &Config::default(),
        &options(&[("AADC_ENABLE", 0.5)]),
        "r",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("must be 0 or 1"), "{e}");
}

#[test]
fn a_truncated_recording_replays_what_it_has() {
    let bytes = recording();
    let cut = &bytes[..bytes.len() / 2 + 5];
    let d = decode(cut, "cut.tlog").unwrap();
    assert_eq!(d.warnings.len(), 1, "{:?}", d.warnings);
    assert!(
        d.warnings[0].starts_with("cut.tlog: byte offset "),
        "{:?}",
        d.warnings
    );
    assert!(d.warnings[0].contains("the last record is cut off"));
    let r = replay(&d.frames, &Config::default(), &options(&[]), "cut.tlog").unwrap();
    assert!(r.span_s > 5.0 && r.span_s < 7.0, "{}", r.span_s);
}

#[test]
fn a_recording_without_an_autopilot_is_refused_by_name() {
    use mavlink::MavHeader;
    use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavAutopilot, MavMessage, MavType};
    let mut bytes = Vec::new();
    for k in 0..5u64 {
        let mut frame = Vec::new();
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..Default::default()
        });
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: k as u8,
        };
        mavlink::write_v2_msg(&mut frame, h, &hb).unwrap();
        encode_record(&mut bytes, START_UNIX_US + 1_000_000 * k, &frame);
    }
    let d = decode(&bytes, "gcs.tlog").unwrap();
    let e = replay(&d.frames, &Config::default(), &options(&[]), "gcs.tlog")
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("gcs.tlog: no autopilot in the recording: 5 frames, heartbeats from 255/190 (MAV_TYPE_GCS)"),
        "{e}"
    );
}

#[test]
fn the_recording_daemons_own_frames_are_kept_out_and_its_estimate_kept() {
    use mavlink::MavHeader;
    use mavlink::dialects::ardupilotmega::{DEBUG_VECT_DATA, MavMessage};
    let bytes = recording();
    let d = decode(&bytes, "r.tlog").unwrap();
    let at_us = d.frames[d.frames.len() / 2].unix_us;
    let mut frame = Vec::new();
    let telemetry = MavMessage::DEBUG_VECT(DEBUG_VECT_DATA {
        name: "TAU_LUM".into(),
        time_usec: 0,
        x: 0.25,
        y: -0.5,
        z: 0.0,
    });
    let daemon = MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 0,
    };
    mavlink::write_v2_msg(&mut frame, daemon, &telemetry).unwrap();
    let mut with_daemon = Vec::new();
    encode_record(&mut with_daemon, at_us, &frame);
    let mut frames = d.frames.clone();
    let mid = frames.len() / 2;
    frames.insert(mid, decode(&with_daemon, "t").unwrap().frames.remove(0));
    let r = replay(&frames, &Config::default(), &options(&[]), "r.tlog").unwrap();
    assert_eq!(r.own_frames, 1);
    let t_at = (at_us - frames[0].unix_us) as f64 * 1e-6;
    for row in &r.rows {
        let expect = (row.record.t_s >= t_at + 0.01).then_some([0.25, -0.5, 0.0]);
        if row.record.t_s < t_at - 0.01 || row.record.t_s >= t_at + 0.01 {
            assert_eq!(row.recorded_tau_lum, expect, "at {}", row.record.t_s);
        }
    }
    assert!(
        trace_csv(&r.rows)
            .lines()
            .next()
            .unwrap()
            .ends_with(",rec_tau_lum_z_nm")
    );
}

#[test]
fn a_held_pose_beyond_the_joints_reach_is_refused() {
    let d = decode(&recording()[..200_000], "r.tlog").unwrap();
    let with_pose = |q: [f64; 4]| Options {
        held_pose: Some(q),
        ..options(&[])
    };
    let e = replay(
        &d.frames,
        &Config::default(),
        &with_pose([100.0, 0.0, 0.0, 0.0]),
        "r",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("--arm-pose") && e.contains("joint 0 at 100.000 rad"),
        "{e}"
    );
    // A pose in reach is taken, on the propeller plane's wrong side too (the swing's rule).
    replay(&d.frames, &Config::default(), &with_pose([0.0; 4]), "r").unwrap();
}

#[test]
fn euler_angles_become_the_quaternion_of_the_same_rotation() {
    use super::drive::attitude_as_quaternion;
    use mavlink::dialects::ardupilotmega::ATTITUDE_DATA;
    use nalgebra::{Rotation3, Vector3};
    let (roll, pitch, yaw) = (0.3_f32, -0.2_f32, 2.5_f32);
    let q = attitude_as_quaternion(&ATTITUDE_DATA {
        time_boot_ms: 1234,
        roll,
        pitch,
        yaw,
        rollspeed: 0.1,
        pitchspeed: -0.2,
        yawspeed: 0.3,
    });
    // Body to earth as MAVLink defines the angles: yaw about z, then pitch about y, then roll
    // about x, composed from the three elementary rotations.
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), f64::from(yaw))
        * Rotation3::from_axis_angle(&Vector3::y_axis(), f64::from(pitch))
        * Rotation3::from_axis_angle(&Vector3::x_axis(), f64::from(roll));
    let from_q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        f64::from(q.q1),
        f64::from(q.q2),
        f64::from(q.q3),
        f64::from(q.q4),
    ))
    .to_rotation_matrix();
    assert!(
        (r.matrix() - from_q.matrix()).abs().max() < 1e-6,
        "{r} {from_q}"
    );
    assert_eq!(q.time_boot_ms, 1234);
    assert_eq!([q.rollspeed, q.pitchspeed, q.yawspeed], [0.1, -0.2, 0.3]);
}

/// A ground station's log of ArduPilot has ATTITUDE, not ATTITUDE_QUATERNION: the same
/// recording with every quaternion sent as Euler angles replays to the same estimate.
#[test]
fn a_recording_with_euler_attitude_only_replays_as_with_quaternions() {
    use mavlink::dialects::ardupilotmega::{ATTITUDE_DATA, MavMessage};
    let d = decode(&recording(), "r.tlog").unwrap();
    // The SITL's own ATTITUDE stream (as PX4's) goes: the quaternions' angles take its place.
    let euler: Vec<_> = d
        .frames
        .iter()
        .filter(|f| !matches!(f.message, MavMessage::ATTITUDE(_)))
        .map(|f| match &f.message {
            MavMessage::ATTITUDE_QUATERNION(a) => {
                let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    f64::from(a.q1),
                    f64::from(a.q2),
                    f64::from(a.q3),
                    f64::from(a.q4),
                ));
                let (roll, pitch, yaw) = q.euler_angles();
                let mut e = f.clone();
                e.message = MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: a.time_boot_ms,
                    roll: roll as f32,
                    pitch: pitch as f32,
                    yaw: yaw as f32,
                    rollspeed: a.rollspeed,
                    pitchspeed: a.pitchspeed,
                    yawspeed: a.yawspeed,
                });
                e
            }
            _ => f.clone(),
        })
        .collect();
    let with_q = replay(&d.frames, &Config::default(), &options(&[]), "q").unwrap();
    let with_e = replay(&euler, &Config::default(), &options(&[]), "e").unwrap();
    assert!(with_q.attitude_from_euler.is_empty());
    assert_eq!(with_e.attitude_from_euler.len(), 1);
    assert_eq!(with_q.rows.len(), with_e.rows.len());
    let worst = with_q
        .rows
        .iter()
        .zip(&with_e.rows)
        .map(|(a, b)| (a.record.tau_lum - b.record.tau_lum).abs().max())
        .fold(0.0, f64::max);
    let peak = with_q
        .rows
        .iter()
        .map(|r| r.record.tau_lum.abs().max())
        .fold(0.0, f64::max);
    assert!(peak > 0.3, "the recording is disturbed: peak τ̂ {peak}");
    assert!(
        worst < 1e-3 * peak,
        "τ̂ differs by {worst} N·m (peak {peak})"
    );
}
