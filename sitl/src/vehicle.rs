//! The whole simulated vehicle on a virtual clock: the flight (plant,
//! autopilot, scenario), the arm's servo bus, the MAVLink endpoint and the
//! truth record. Pure: no sockets, no OS clock. `aadc sim` drives it
//! in-process; `aadc-sitl` wraps it in tokio.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;
use nalgebra::UnitQuaternion;

use crate::arm::{JOINTS, JointState};
use crate::flight::{Flight, FlightConfig, FlightError};
use crate::mav::{AutopilotKind, Endpoint, Link, Personality, Snapshot};
use crate::rotors::PerRotor;
use crate::scenario::Scenario;
use crate::truth::TruthRow;

/// The arm's servos as the plant sees them: whatever is commanded over the
/// bus is what the joints do.
pub trait ServoBus {
    /// Instruction bytes from a bus client at `now_s`; status replies with
    /// the times at which they finish arriving.
    fn receive(&mut self, bytes: &[u8], now_s: f64) -> Vec<(f64, Vec<u8>)>;
    /// Moves every servo's profile on to `now_s`.
    fn advance(&mut self, now_s: f64);
    /// The joints' present angles, rates and accelerations.
    fn joints(&self) -> JointState;
}

/// An arm that holds its pose and ignores the bus (tests, benchmarks).
#[derive(Debug, Clone, Copy, Default)]
pub struct HeldArm(pub [f64; JOINTS]);

impl ServoBus for HeldArm {
    fn receive(&mut self, _bytes: &[u8], _now_s: f64) -> Vec<(f64, Vec<u8>)> {
        Vec::new()
    }
    fn advance(&mut self, _now_s: f64) {}
    fn joints(&self) -> JointState {
        JointState {
            q: self.0,
            ..JointState::default()
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct VehicleConfig {
    pub flight: FlightConfig,
    /// Truth rows per simulated second.
    pub truth_rate_hz: f64,
    /// MAVLink system id of the autopilot.
    pub system_id: u8,
    /// The autopilot it plays (what its MAVLink side sends, and its parameters).
    pub personality: Personality,
}

impl VehicleConfig {
    /// The paper vehicle (the plant's defaults) flying `scenario`.
    pub fn for_scenario(scenario: &Scenario) -> VehicleConfig {
        VehicleConfig::new(crate::plant::PlantParams::default(), scenario)
    }

    /// `plant` flying `scenario`, played as PX4 with motor k on output k.
    pub fn new(plant: crate::plant::PlantParams, scenario: &Scenario) -> VehicleConfig {
        let personality = Personality::new(AutopilotKind::Px4, plant.rotors.used());
        VehicleConfig {
            flight: FlightConfig::new(plant, scenario),
            truth_rate_hz: 200.0,
            system_id: 1,
            personality,
        }
    }
}

#[derive(Clone)]
pub struct Vehicle<B: ServoBus> {
    flight: Flight,
    bus: B,
    mav: Endpoint,
    outbox: Vec<(Link, Vec<u8>)>,
    truth: Vec<TruthRow>,
    truth_period_s: f64,
    next_truth_s: f64,
}

impl<B: ServoBus> Vehicle<B> {
    /// Boots at time 0 in trimmed hover for the bus's present pose.
    pub fn new(
        config: VehicleConfig,
        scenario: Scenario,
        mut bus: B,
    ) -> Result<Vehicle<B>, FlightError> {
        if !(config.truth_rate_hz.is_finite() && config.truth_rate_hz > 0.0) {
            return Err(FlightError::BadRate {
                field: "truth_rate_hz",
                value: config.truth_rate_hz,
            });
        }
        bus.advance(0.0);
        let rows =
            ((scenario.settle_s + scenario.duration_s) * config.truth_rate_hz).ceil() as usize + 2;
        let rotors = config.flight.plant.rotors.used();
        if config.personality.motors() != rotors {
            return Err(FlightError::Personality(format!(
                "the autopilot drives {} motors, the vehicle has {rotors} rotors",
                config.personality.motors()
            )));
        }
        // The cascade flies the values its parameters are served with.
        let mut flight_config = config.flight;
        for (name, _) in flight_config.autopilot.tuning() {
            if let Some(value) = config.personality.param(name) {
                flight_config
                    .autopilot
                    .set_tuning(name, value)
                    .map_err(FlightError::Personality)?;
            }
        }
        let mav = Endpoint::with_personality(config.system_id, config.personality)
            .map_err(FlightError::Personality)?;
        let flight = Flight::new(flight_config, scenario, bus.joints())?;
        let mut v = Vehicle {
            flight,
            bus,
            mav,
            outbox: Vec::new(),
            truth: Vec::with_capacity(rows.min(1 << 24)),
            truth_period_s: 1.0 / config.truth_rate_hz,
            next_truth_s: 0.0,
        };
        v.record_and_publish();
        Ok(v)
    }

    /// Seconds since boot (the start of the pre-roll).
    pub fn time(&self) -> f64 {
        self.flight.time()
    }
    /// Scenario time: negative during the pre-roll.
    pub fn scenario_time(&self) -> f64 {
        self.flight.scenario_time()
    }
    /// Whether the scenario's measured part is over.
    pub fn finished(&self) -> bool {
        self.scenario_time() >= self.flight.scenario().duration_s - 1e-9
    }

    /// Advances in plant steps to the last step boundary at or before `t`; every stream
    /// sample due on the way goes out, each at its step (an in-process peer on the same
    /// virtual clock).
    pub fn step_to(&mut self, t: f64) {
        self.advance_to(t, true);
    }

    /// As [`Vehicle::step_to`], for a driver on the wall clock that ran late (`aadc-sitl`
    /// woken after a stall): the plant and the truth take every step, but the streams go out
    /// once, at the last step, with the state then. An autopilot's streams run on a steady
    /// clock and drop the samples they were late for rather than sending them in a burst; a
    /// burst would hand the companion samples that are stale on arrival, bunched closer than
    /// its cycle.
    pub fn catch_up_to(&mut self, t: f64) {
        self.advance_to(t, false);
        self.publish();
    }

    fn advance_to(&mut self, t: f64, publish_each_step: bool) {
        let dt = self.flight.dt();
        while self.time() + dt <= t + 1e-9 {
            let next = self.time() + dt;
            self.bus.advance(next);
            let joints = self.bus.joints();
            self.flight.step(&joints);
            self.record();
            if publish_each_step {
                self.publish();
            }
        }
    }

    fn record_and_publish(&mut self) {
        self.record();
        self.publish();
    }

    fn record(&mut self) {
        let now = self.time();
        if now + 1e-9 >= self.next_truth_s {
            self.truth.push(self.flight.truth());
            self.next_truth_s += self.truth_period_s;
        }
    }

    fn publish(&mut self) {
        let now = self.time();
        if self.mav.due(now) {
            let snap = self.snapshot();
            self.mav.poll(&snap, &mut self.outbox);
        }
    }

    fn snapshot(&self) -> Snapshot {
        let plant = self.flight.plant();
        let body = plant.body();
        let rotors = &plant.params().rotors;
        let speeds = *plant.rotor_speeds();
        Snapshot {
            time_s: self.time(),
            position: body.position,
            velocity: body.velocity,
            attitude: UnitQuaternion::new_normalize(body.attitude),
            gyro: self.flight.gyro(),
            accel: plant.specific_force(),
            rotor_cmd: self.flight.autopilot_output().rotor_cmd,
            rotor_speed: speeds,
            max_rotor_speed: rotors.max_speed,
            rotor_power_w: std::array::from_fn(|i| {
                rotors.k_m * rotors.thrust(speeds[i]) * speeds[i]
            }),
        }
    }

    /// MAVLink bytes that arrived on `link` now.
    pub fn mavlink_in(&mut self, link: Link, bytes: &[u8]) {
        let now = self.time();
        self.mav.receive(link, bytes, now);
        // Forwards and acknowledgements leave without waiting for the next step.
        if self.mav.due(now) {
            let snap = self.snapshot();
            self.mav.poll(&snap, &mut self.outbox);
        }
    }

    /// A decoded message that arrived on `link` now (an in-process peer).
    pub fn mavlink_in_message(&mut self, link: Link, header: MavHeader, message: &MavMessage) {
        let bytes = crate::mav::encode(header, message);
        self.mavlink_in(link, &bytes);
    }

    /// MAVLink frames to send, each tagged with its link, oldest first.
    pub fn mavlink_out(&mut self) -> Vec<(Link, Vec<u8>)> {
        std::mem::take(&mut self.outbox)
    }

    /// Servo-bus bytes from a client now; replies with their arrival times.
    pub fn servo_in(&mut self, bytes: &[u8]) -> Vec<(f64, Vec<u8>)> {
        let now = self.time();
        self.bus.receive(bytes, now)
    }

    pub fn flight(&self) -> &Flight {
        &self.flight
    }
    pub fn bus(&self) -> &B {
        &self.bus
    }
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }
    pub fn mavlink(&self) -> &Endpoint {
        &self.mav
    }
    /// The endpoint, to change stream intervals directly (e.g. silence the
    /// GCS link when nobody listens).
    pub fn mavlink_mut(&mut self) -> &mut Endpoint {
        &mut self.mav
    }
    pub fn truth(&self) -> &[TruthRow] {
        &self.truth
    }
    pub fn take_truth(&mut self) -> Vec<TruthRow> {
        std::mem::take(&mut self.truth)
    }
    /// The rotors' actual speeds now, rad/s.
    pub fn rotor_speeds(&self) -> PerRotor {
        *self.flight.plant().rotor_speeds()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mav::decode;
    use mavlink::dialects::ardupilotmega as apm;

    /// A bus whose servos swing joint 2 on their own, as if commanded.
    struct Swinging {
        t: f64,
    }
    impl ServoBus for Swinging {
        fn receive(&mut self, _b: &[u8], _t: f64) -> Vec<(f64, Vec<u8>)> {
            Vec::new()
        }
        fn advance(&mut self, t: f64) {
            self.t = t;
        }
        fn joints(&self) -> JointState {
            let w = 3.0;
            let mut j = JointState::default();
            j.q[1] = 0.5 * (w * self.t).sin();
            j.qd[1] = 0.5 * w * (w * self.t).cos();
            j.qdd[1] = -0.5 * w * w * (w * self.t).sin();
            j
        }
    }

    /// The paper hexarotor's motors on outputs 1-6.
    const HEX: [usize; 6] = [0, 1, 2, 3, 4, 5];

    /// A cascade parameter set on the personality is what the cascade flies, and what the
    /// vehicle answers PARAM_REQUEST_READ with.
    #[test]
    fn the_cascade_flies_the_parameters_it_serves() {
        use crate::autopilot::{Autopilot, Controller};
        for (kind, controller, setting) in [
            (AutopilotKind::Px4, Controller::Px4, "MC_PR_INT_LIM=0.15"),
            (
                AutopilotKind::ArduPilot,
                Controller::ArduPilot,
                "ATC_RAT_PIT_IMAX=0.25",
            ),
        ] {
            let scenario = Scenario {
                controller,
                ..Scenario::builtin("sim2").unwrap()
            };
            let mut config = VehicleConfig::for_scenario(&scenario);
            config.personality =
                Personality::with_cascade_settings(kind, &HEX, controller, &[setting.into()])
                    .unwrap();
            let (name, value) = setting.split_once('=').unwrap();
            let value: f64 = value.parse().unwrap();
            assert_eq!(config.personality.param(name), Some(value));
            let v = Vehicle::new(config, scenario, HeldArm::default()).unwrap();
            let flown = match v.flight().autopilot() {
                Autopilot::Px4(a) => a.px4_params().mc_rate_int_lim.y,
                Autopilot::ArduPilot(a) => a.ardupilot_params().atc_rat_imax.y,
                Autopilot::Paper(_) => unreachable!(),
            };
            assert_eq!(flown, value, "{setting}");
            assert_eq!(v.mav.personality().param(name), Some(value));
        }
        // A name neither the outputs nor the cascade has is refused.
        let err = Personality::with_cascade_settings(
            AutopilotKind::Px4,
            &HEX,
            Controller::Paper,
            &["MC_PR_INT_LIM=0.15".into()],
        )
        .unwrap_err();
        assert!(err.contains("MC_PR_INT_LIM"), "{err}");
    }

    #[test]
    fn the_arm_does_what_the_servos_do() {
        let scenario = Scenario::builtin("sim1").unwrap();
        let config = VehicleConfig::for_scenario(&scenario);
        let mut v = Vehicle::new(config, scenario, Swinging { t: 0.0 }).unwrap();
        v.step_to(0.7);
        let expected = v.bus().joints();
        assert_eq!(v.flight().plant().joints().q, expected.q);
        assert_eq!(v.truth().last().unwrap().joints, expected.q);
        // Swinging the arm fore and aft pitches the vehicle.
        let (_, pitch, _) = v.flight().plant().euler();
        assert!(pitch.abs() > 1e-3, "{pitch}");
    }

    #[test]
    fn truth_rows_cover_the_pre_roll_and_the_scenario() {
        let scenario = Scenario {
            settle_s: 1.0,
            duration_s: 2.0,
            ..Scenario::builtin("sim2").unwrap()
        };
        let config = VehicleConfig::for_scenario(&scenario);
        let mut v = Vehicle::new(config, scenario, HeldArm::default()).unwrap();
        assert!((v.scenario_time() + 1.0).abs() < 1e-12);
        while !v.finished() {
            let t = v.time() + 0.05;
            v.step_to(t);
        }
        let rows = v.truth();
        assert_eq!(rows.first().unwrap().t_s, -1.0);
        assert!((rows.last().unwrap().t_s - 2.0).abs() < 1e-9);
        // At least 100 rows per simulated second.
        assert!(rows.len() >= 300, "{}", rows.len());
        assert!(rows.windows(2).all(|w| w[1].t_s > w[0].t_s));
    }

    #[test]
    fn an_in_process_peer_sets_an_interval_with_a_decoded_message() {
        let scenario = Scenario::builtin("sim2").unwrap();
        let config = VehicleConfig::for_scenario(&scenario);
        let mut v = Vehicle::new(config, scenario, HeldArm::default()).unwrap();
        let cmd = MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
            command: apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            param1: 31.0,
            param2: 5_000.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        let from = MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: 0,
        };
        v.mavlink_in_message(Link::Onboard, from, &cmd);
        v.step_to(1.0);
        let msgs: Vec<_> = v
            .mavlink_out()
            .into_iter()
            .filter(|(l, _)| *l == Link::Onboard)
            .flat_map(|(_, b)| decode(&b))
            .collect();
        let ack = msgs.iter().find_map(|(_, m)| match m {
            MavMessage::COMMAND_ACK(a) => Some(a.result),
            _ => None,
        });
        assert_eq!(ack, Some(apm::MavResult::MAV_RESULT_ACCEPTED));
        let n = msgs
            .iter()
            .filter(|(_, m)| matches!(m, MavMessage::ATTITUDE_QUATERNION(_)))
            .count();
        // 200 Hz over one second, plus the one sent at boot.
        assert!(n.abs_diff(202) <= 1, "{n}");
    }

    /// Attitude timestamps sent on the onboard link.
    fn attitude_times_ms(out: &[(Link, Vec<u8>)]) -> Vec<u32> {
        out.iter()
            .filter(|(l, _)| *l == Link::Onboard)
            .flat_map(|(_, b)| decode(b))
            .filter_map(|(_, m)| match m {
                MavMessage::ATTITUDE(a) => Some(a.time_boot_ms),
                _ => None,
            })
            .collect()
    }

    /// A driver woken 35 ms late gets one sample of each stream, the newest, not the three
    /// it was late for; the streams then go on at their rate from it (the next is an
    /// interval later, not at the next tick of the old grid, 5 ms on), and the truth has
    /// every row.
    #[test]
    fn a_late_catch_up_drops_the_samples_it_was_late_for() {
        let scenario = Scenario::builtin("sim1").unwrap();
        let config = VehicleConfig::for_scenario(&scenario);
        let mut v = Vehicle::new(config, scenario, HeldArm::default()).unwrap();
        v.catch_up_to(0.1);
        let rows = v.truth().len();
        v.mavlink_out();
        v.catch_up_to(0.135);
        assert_eq!(
            attitude_times_ms(&v.mavlink_out()),
            vec![135],
            "the newest sample only"
        );
        assert_eq!(v.truth().len() - rows, 7, "every truth row (200 Hz)");
        let mut sent = vec![135];
        for k in 1..=100 {
            v.catch_up_to(0.135 + f64::from(k) * 0.001);
            sent.extend(attitude_times_ms(&v.mavlink_out()));
        }
        // 100 ms at 100 Hz (a sample on the step boundary may fall one step later).
        assert!((10..=11).contains(&sent.len()), "{sent:?}");
        assert!(
            sent.windows(2).all(|w| (10..=11).contains(&(w[1] - w[0]))),
            "{sent:?}"
        );
    }

    #[test]
    fn mavlink_streams_flow_on_the_virtual_clock() {
        let scenario = Scenario::builtin("sim1").unwrap();
        let config = VehicleConfig::for_scenario(&scenario);
        let mut v = Vehicle::new(config, scenario, HeldArm::default()).unwrap();
        v.step_to(1.0);
        let out = v.mavlink_out();
        let attitudes = attitude_times_ms(&out);
        assert!(attitudes.len().abs_diff(101) <= 1, "{}", attitudes.len());
        assert_eq!(attitudes[1] - attitudes[0], 10);
        // HIGHRES_IMU's accelerometer sees the hover: specific force ≈ -g along z.
        let zacc = out
            .iter()
            .flat_map(|(_, b)| decode(b))
            .find_map(|(_, m)| match m {
                MavMessage::HIGHRES_IMU(i) => Some(i.zacc),
                _ => None,
            })
            .unwrap();
        assert!((zacc + 9.81).abs() < 0.01, "{zacc}");
    }
}
