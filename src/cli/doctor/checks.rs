//! The doctor's judgement: a pure function from what was seen (and what the configuration
//! expects) to findings in plain words. No I/O here, so every misconfiguration can be tested.

mod bus;
mod home;
mod landed;
mod link;
pub mod outputs;
mod thrust;
mod tuning;

pub use tuning::IntegratorLoad;

use super::findings::Finding;
use super::observations::Observations;
use crate::airframe::Airframe;
use crate::core::inputs::MotorMap;

/// An input stream the daemon requests, at its configured rate (the core's own list).
pub type ExpectedStream = crate::core::inputs::StreamSpec;

/// What a ready vehicle looks like, from the configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Expectations {
    pub streams: Vec<ExpectedStream>,
    /// The stream whose messages carry the motor outputs.
    pub torque_stream_id: u32,
    pub airframe: Airframe,
    /// How the daemon reads the motors: source, output channels, thrust curve.
    pub motor_map: MotorMap,
    /// Vehicle, arm and payload, N.
    pub weight_n: f64,
    pub failsafe_timeout_s: f64,
    /// Joints, then the gripper.
    pub servo_ids: Vec<u8>,
    pub servo_model_number: u16,
    pub servo_baud: u32,
    /// What the arm's static torque takes of the autopilot's rate integrators in a hover.
    pub integrator_load: IntegratorLoad,
    /// The swing waits for the autopilot's IN_AIR (`daemon.swing_only_in_air`): its landed
    /// state is asked for and judged.
    pub landed_state: bool,
}

/// The parameters the doctor asks the autopilot for: the output mapping and thrust curve's,
/// and the tuning's that interact with the swing.
pub fn params_to_read(kind: super::observations::AutopilotKind) -> Vec<String> {
    let mut names = outputs::params_to_read(kind);
    names.extend(tuning::params_to_read(kind));
    names
}

/// Every finding, link first, then streams, torque source, servo bus and home pose.
pub fn diagnose(expect: &Expectations, seen: &Observations) -> Vec<Finding> {
    let mut findings = link::check(expect, &seen.link);
    findings.extend(thrust::check(expect, &seen.link));
    findings.extend(outputs::check(expect, &seen.link));
    findings.extend(bus::check(expect, &seen.bus));
    findings.extend(home::check(&seen.home));
    findings.extend(tuning::check(&expect.integrator_load, &seen.link));
    findings.extend(landed::check(expect, &seen.link));
    findings
}

/// The home-pose findings alone.
#[cfg(test)]
pub fn diagnose_home(home: &super::observations::HomePose) -> Vec<Finding> {
    home::check(home)
}

#[cfg(test)]
pub(crate) mod fixtures {
    //! A healthy vehicle as observed, for tests to break one thing at a time.
    use super::*;
    use crate::cli::doctor::observations::*;
    use mavlink::MessageData;
    use mavlink::dialects::ardupilotmega::{
        ACTUATOR_OUTPUT_STATUS_DATA, ATTITUDE_QUATERNION_DATA, MavLandedState,
    };

    pub fn expectations() -> Expectations {
        Expectations {
            streams: vec![
                ExpectedStream {
                    message_id: ATTITUDE_QUATERNION_DATA::ID,
                    name: "ATTITUDE_QUATERNION",
                    rate_hz: 100.0,
                    rate_key: "mavlink.attitude_hz",
                },
                ExpectedStream {
                    message_id: ACTUATOR_OUTPUT_STATUS_DATA::ID,
                    name: "ACTUATOR_OUTPUT_STATUS",
                    rate_hz: 100.0,
                    rate_key: "mavlink.actuator_hz",
                },
            ],
            torque_stream_id: ACTUATOR_OUTPUT_STATUS_DATA::ID,
            airframe: Airframe::paper_hexarotor(),
            motor_map: crate::core::CoreSettings::from_config(&crate::config::Config::default())
                .unwrap()
                .motor_map(),
            weight_n: 3.752 * 9.81,
            failsafe_timeout_s: 0.5,
            servo_ids: vec![11, 12, 13, 14, 15],
            servo_model_number: 1020,
            servo_baud: 1_000_000,
            integrator_load: crate::cli::doctor::integrator_load(&crate::config::Config::default())
                .unwrap(),
            landed_state: true,
        }
    }

    pub fn regular_arrivals(rate_hz: f64, window_s: f64) -> Vec<Arrival> {
        let n = (rate_hz * window_s).round() as usize;
        (0..n)
            .map(|i| {
                let t = i as f64 / rate_hz;
                Arrival {
                    at_s: t,
                    sender_time_s: Some(100.0 + t),
                }
            })
            .collect()
    }

    /// Rotor speeds that make exactly `thrust_n` over six equal rotors.
    pub fn hover_outputs(thrust_n: f64) -> MotorSample {
        let omega = (thrust_n / 6.0 / 8.54858e-6).sqrt();
        Ok(vec![omega; 6])
    }

    /// A PX4 with motor k on output k, 1000-2000 µs and THR_MDL_FAC = 1: what the default
    /// configuration (speed_linear) expects.
    pub fn px4_params() -> Vec<(String, f64)> {
        use autopilot_params::px4;
        let mut p: Vec<(String, f64)> = (1..=px4::MAIN_OUTPUTS)
            .flat_map(|n| {
                [
                    (
                        px4::output_function(n),
                        if n <= 6 { px4::motor_function(n) } else { 0.0 },
                    ),
                    (px4::output_min(n), px4::OUTPUT_MIN_DEFAULT_US),
                    (px4::output_max(n), px4::OUTPUT_MAX_DEFAULT_US),
                ]
            })
            .collect();
        p.push((px4::THR_MDL_FAC.name.into(), px4::SPEED_LINEAR_THR_MDL_FAC));
        // PX4's defaults for the tuning the swing interacts with.
        for param in [
            px4::MC_RR_INT_LIM,
            px4::MC_PR_INT_LIM,
            px4::MC_ROLLRATE_I,
            px4::MC_PITCHRATE_I,
            px4::MPC_XY_P,
            px4::MPC_XY_VEL_P_ACC,
            px4::MC_AIRMODE,
        ] {
            p.push((param.name.into(), param.default));
        }
        p
    }

    /// The healthy vehicle's link with the autopilot as `kind`, its parameters `params`.
    pub fn heard_from(kind: AutopilotKind, params: Vec<(String, f64)>) -> LinkObservation {
        let mut link = healthy().link;
        if let LinkObservation::Listened {
            heartbeat: Some(hb),
            autopilot_params,
            ..
        } = &mut link
        {
            hb.kind = kind;
            *autopilot_params = params;
        }
        link
    }

    pub fn healthy() -> Observations {
        let e = expectations();
        let streams = e
            .streams
            .iter()
            .map(|s| StreamObservation {
                message_id: s.message_id,
                answer: IntervalAnswer::Accepted,
                arrivals: regular_arrivals(s.rate_hz, 2.0),
            })
            .collect();
        let ok_servo = ServoState {
            model_number: 1020,
            firmware: 48,
            return_delay_raw: 0,
            shutdown: 0x34,
            hardware_error: 0,
        };
        Observations {
            link: LinkObservation::Listened {
                url: "udpin:0.0.0.0:14540".into(),
                heartbeat_wait_s: 2.5,
                heartbeat: Some(AutopilotHeartbeat {
                    system_id: 1,
                    component_id: 1,
                    kind: AutopilotKind::Px4,
                    armed: true,
                }),
                other_heartbeats: 0,
                mavlink1_frames: 0,
                window_s: 2.0,
                streams,
                motor_samples: vec![hover_outputs(e.weight_n); 20],
                autopilot_params: px4_params(),
                landed_state: Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND),
            },
            bus: BusObservation::Probed {
                path: "/dev/u2d2".into(),
                adapter: AdapterLatency::Ftdi {
                    latency_timer_ms: 1,
                },
                servos: e
                    .servo_ids
                    .iter()
                    .map(|&id| (id, ServoFound::Answered(ok_servo)))
                    .collect(),
            },
            home: HomePose {
                q_rad: [0.0, -1.0, 1.0, 0.0],
                q_min_rad: [-std::f64::consts::PI, -2.05, -2.0, -1.8],
                q_max_rad: [std::f64::consts::PI, 2.05, 1.53, 2.0],
                link_com_z_m: [0.1, 0.15, 0.2, 0.25],
                d_s_m: 0.0,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::doctor::findings::{Severity, ready};

    #[test]
    fn a_healthy_vehicle_is_ready_and_every_part_is_reported() {
        let findings = diagnose(&fixtures::expectations(), &fixtures::healthy());
        let problems: Vec<_> = findings
            .iter()
            .filter(|f| f.severity != Severity::Ok)
            .collect();
        assert!(problems.is_empty(), "{problems:#?}");
        assert!(ready(&findings));
        // link, 2 streams, 2 timings, torque source, motor outputs, adapter, 5 servos, home
        // pose, 4 tuning, landed state
        assert_eq!(findings.len(), 19, "{findings:#?}");
    }
}
