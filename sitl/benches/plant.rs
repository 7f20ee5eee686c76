//! Plant + autopilot in-process at 1 kHz (autopilot at 250 Hz): 30 s of
//! sim2 flight per iteration. Target: < 60 ms, i.e. ≥ 500× real time.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Duration;

use sitl::arm::JointState;
use sitl::flight::{Flight, FlightConfig};
use sitl::mav::Link;
use sitl::scenario::Scenario;
use sitl::servos::arm_bus;
use sitl::vehicle::{Vehicle, VehicleConfig};

/// sim2 without its pre-roll, in trimmed hover at q = 0 with the ball.
fn sim2_start() -> Flight {
    let scenario = Scenario {
        settle_s: 0.0,
        ..Scenario::builtin("sim2").unwrap()
    };
    let config = FlightConfig::for_scenario(&scenario);
    Flight::new(config, scenario, JointState::default()).unwrap()
}

fn thirty_seconds_of_sim2(c: &mut Criterion) {
    let start = sim2_start();
    let joints = *start.plant().joints();
    let steps = (30.0 / start.dt()).round() as usize;
    c.bench_function("plant_autopilot_1khz_30s", |b| {
        b.iter(|| {
            let mut flight = start.clone();
            for _ in 0..steps {
                flight.step(black_box(&joints));
            }
            black_box(flight.plant().body().position)
        })
    });
}

/// The same with the arm swinging all the time (every step re-evaluates
/// the arm's mass properties twice): the cost of an AADC run.
fn thirty_seconds_swinging(c: &mut Criterion) {
    let start = sim2_start();
    let dt = start.dt();
    let steps = (30.0 / dt).round() as usize;
    let swing = |t: f64| {
        let (s, c) = (1.5 * t).sin_cos();
        JointState {
            q: [0.5 * s, 0.3 * s, -0.3 * s, 0.2 * s],
            qd: [0.75 * c, 0.45 * c, -0.45 * c, 0.3 * c],
            qdd: [-1.125 * s, -0.675 * s, 0.675 * s, -0.45 * s],
        }
    };
    let path: Vec<JointState> = (1..=steps).map(|k| swing(k as f64 * dt)).collect();
    c.bench_function("plant_autopilot_1khz_30s_arm_swinging", |b| {
        b.iter(|| {
            let mut flight = start.clone();
            for j in &path {
                flight.step(black_box(j));
            }
            black_box(flight.plant().body().position)
        })
    });
}

/// The whole vehicle as `aadc sim` drives it: sim2 with its 20 s pre-roll
/// (50 s), mock servo bus, MAVLink streams on the onboard link, truth rows.
fn whole_vehicle_sim2(c: &mut Criterion) {
    let scenario = Scenario::builtin("sim2").unwrap();
    let config = VehicleConfig::for_scenario(&scenario);
    let mut start = Vehicle::new(config, scenario, arm_bus()).unwrap();
    start.mavlink_mut().silence(Link::Gcs);
    c.bench_function("vehicle_sim2_50s_mockbus_mavlink", |b| {
        b.iter_batched(
            || start.clone(),
            |mut v| {
                let mut frames = 0usize;
                while !v.finished() {
                    let t = v.time() + 0.004;
                    v.step_to(t);
                    frames += v.mavlink_out().len();
                }
                black_box(frames)
            },
            criterion::BatchSize::LargeInput,
        )
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = thirty_seconds_of_sim2, thirty_seconds_swinging, whole_vehicle_sim2
}
criterion_main!(benches);
