//! One full daemon cycle in-process: decode an ATTITUDE_QUATERNION and an
//! ACTUATOR_OUTPUT_STATUS frame → core (observer, target, warm-started SQP solve, speed limit,
//! pose check) → encode the Sync Write of the goals. The vehicle is swinging against a slowly
//! turning lumped torque, so every cycle solves. Besides criterion's estimate, the per-cycle
//! times are collected and their median and 99th percentile printed.

use std::time::{Duration, Instant};

use aadc::config::Config;
use aadc::core::{Core, CoreSettings, ServoReading, ServoReadings, ServoRequest, SolverPlanner};
use aadc::model::ArmModel;
use criterion::{Criterion, criterion_group, criterion_main};
use dynamixel::protocol::Instruction;
use mavlink::dialects::ardupilotmega::{
    ACTUATOR_OUTPUT_STATUS_DATA, ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA, MavAutopilot,
    MavMessage, MavModeFlag, MavType,
};
use mavlink::{MavHeader, MavlinkVersion};

const AUTOPILOT: MavHeader = MavHeader {
    system_id: 1,
    component_id: 1,
    sequence: 0,
};

fn frame(msg: &MavMessage) -> Vec<u8> {
    let mut out = Vec::new();
    mavlink::write_v2_msg(&mut out, AUTOPILOT, msg).expect("encode");
    out
}

fn decode(bytes: &[u8]) -> (MavHeader, MavMessage) {
    let mut reader = mavlink::MavlinkReader::new(bytes);
    reader
        .read_message::<MavMessage>(MavlinkVersion::V2)
        .expect("decode")
}

/// Frames of cycle `k` at 100 Hz: level attitude with small rates, and motor outputs whose
/// roll/pitch imbalance turns slowly (a lumped torque of about 0.5 N·m).
fn inputs(k: u32) -> (Vec<u8>, Vec<u8>) {
    let t = f64::from(k) * 0.01;
    let att = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
        time_boot_ms: 1000 + 10 * k,
        q1: 1.0,
        rollspeed: (0.01 * (3.0 * t).sin()) as f32,
        pitchspeed: (0.01 * (2.0 * t).cos()) as f32,
        ..Default::default()
    });
    let mut actuator = [0.0f32; 32];
    let phase = 0.2 * t;
    for (i, u) in actuator.iter_mut().take(6).enumerate() {
        let angle = [90.0f64, -90.0, -30.0, 150.0, 30.0, -150.0][i].to_radians();
        // PX4's pulse in µs (the paper vehicle: linear in rotor speed).
        *u = (1000.0 + 1000.0 * (0.77 + 0.04 * (angle - phase).cos())) as f32;
    }
    let act = MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
        time_usec: u64::from(1000 + 10 * k) * 1000,
        active: 6,
        actuator,
    });
    (frame(&att), frame(&act))
}

struct Rig {
    core: Core,
    k: u32,
    goals: Vec<(u8, i32)>,
    now: f64,
    /// STATUSTEXTs the core sent (to explain a failed run).
    texts: Vec<String>,
}

impl Rig {
    fn new() -> Self {
        let mut config = Config::default();
        config.daemon.enable_at_start = true;
        let settings = CoreSettings::from_config(&config).unwrap();
        let planner = Box::new(SolverPlanner::new(&config).unwrap());
        let mut core = Core::new(settings, Box::new(ArmModel::new(&config)), planner, 0.0).unwrap();
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_HEXAROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            ..Default::default()
        });
        core.handle_mavlink(0.0, &AUTOPILOT, &hb, false);
        let home: Vec<(u8, i32)> = (11..15).map(|id| (id, 2048)).collect();
        let mut rig = Rig {
            core,
            k: 0,
            goals: home,
            now: 0.0005, // polled just after each cycle is due, as a driver at its deadline
            texts: Vec::new(),
        };
        // Two seconds to settle into swinging.
        for _ in 0..200 {
            rig.cycle();
        }
        assert_eq!(rig.core.state().name(), "active");
        rig
    }

    fn cycle(&mut self) -> usize {
        let (att, act) = self.prepare();
        self.run_cycle(&att, &act)
    }

    /// What happens between cycles (heartbeat, servo readings), untimed; the cycle's frames.
    fn prepare(&mut self) -> (Vec<u8>, Vec<u8>) {
        self.k += 1;
        self.now += 0.01;
        if self.k.is_multiple_of(100) {
            let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                mavtype: MavType::MAV_TYPE_HEXAROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
                ..Default::default()
            });
            self.core.handle_mavlink(self.now, &AUTOPILOT, &hb, false);
        }
        // The servos reached the last goals (readings arrive between cycles).
        let outcomes = self
            .goals
            .iter()
            .map(|&(id, raw)| {
                (
                    id,
                    Ok(ServoReading {
                        position_raw: raw,
                        velocity_raw: Some(0),
                        hardware_alert: false,
                    }),
                )
            })
            .collect();
        self.core
            .handle_servo_readings(self.now, &ServoReadings { outcomes });
        inputs(self.k)
    }

    /// The timed part; returns the Sync Write bytes' length (so nothing is optimised away).
    fn run_cycle(&mut self, att: &[u8], act: &[u8]) -> usize {
        let (h, m) = decode(act);
        self.core.handle_mavlink(self.now, &h, &m, false);
        let (h, m) = decode(att);
        self.core.handle_mavlink(self.now, &h, &m, false);
        self.core.handle_timeout(self.now);
        let mut bytes = 0;
        let out = self.core.poll_outbox();
        for m in &out.mavlink {
            if let MavMessage::STATUSTEXT(t) = m {
                self.texts.push(t.text.to_str().unwrap_or("").to_string());
            }
        }
        for request in out.servo {
            if let ServoRequest::WriteGoals { goals } = request {
                let data = goals
                    .iter()
                    .map(|(id, raw)| (*id, raw.to_le_bytes().to_vec()))
                    .collect();
                let packet = Instruction::SyncWrite {
                    address: 116,
                    length: 4,
                    data,
                }
                .encode()
                .unwrap();
                bytes += packet.len();
                self.goals = goals;
            }
        }
        bytes
    }
}

fn cycle(c: &mut Criterion) {
    let mut rig = Rig::new();
    let mut samples: Vec<Duration> = Vec::new();
    c.bench_function(
        "daemon cycle (decode → observer → solve → Sync Write)",
        |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let (att, act) = rig.prepare();
                    let t0 = Instant::now();
                    let n = rig.run_cycle(&att, &act);
                    let dt = t0.elapsed();
                    assert!(
                        n > 0,
                        "a cycle without a Sync Write: {:?} {:?} at {} (next {}) {:?}",
                        rig.core.state(),
                        rig.core.counters(),
                        rig.now,
                        rig.core.poll_timeout(),
                        rig.texts.last()
                    );
                    samples.push(dt);
                    total += dt;
                }
                total
            })
        },
    );
    assert_eq!(
        rig.core.state().name(),
        "active",
        "still swinging at the end"
    );
    let plan = rig.core.last_plan().expect("a solve ran");
    println!(
        "last solve: {} in {} iterations, {:.1} µs by the solver's clock, target {:?}; {:?}",
        plan.status,
        plan.iterations,
        plan.solve_us,
        plan.tau,
        rig.core.counters()
    );
    samples.sort();
    let pct = |p: f64| samples[((samples.len() - 1) as f64 * p) as usize].as_secs_f64() * 1e6;
    println!(
        "daemon cycle over {} cycles: median {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        samples.len(),
        pct(0.5),
        pct(0.99),
        pct(1.0)
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3))
        .sample_size(30);
    targets = cycle
}
criterion_main!(benches);
