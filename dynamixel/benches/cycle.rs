//! One control cycle for the four joints: Sync Write of the goals, then Fast Sync Read of
//! the present positions, through the client and the mock bus over the in-memory
//! transport. Criterion measures the host-side cost (the transport runs in virtual time,
//! so no wire time is waited for); the simulated wire time per cycle at 1-4 Mbps, and the
//! loop rate that it and the host cost allow, are printed after.

use criterion::{Criterion, criterion_group, criterion_main};
use dynamixel::client::Client;
use dynamixel::mock::MockBus;
use dynamixel::transaction::Timing;
use dynamixel::transport::MockTransport;
use dynamixel::xm430;
use std::hint::black_box;
use std::time::{Duration, Instant};

const JOINTS: [u8; 4] = [11, 12, 13, 14];

/// A bus set up as `aadc servo setup` leaves it: Return Delay Time 0, torque on.
fn client(baud: u32) -> Client<MockTransport> {
    let mut bus = MockBus::new(&JOINTS, baud);
    for id in JOINTS {
        let s = bus.servo_mut(id).expect("servo on the bus");
        s.write(xm430::RETURN_DELAY_TIME.address, &[0], 0.0)
            .expect("RDT 0");
        s.write(xm430::TORQUE_ENABLE.address, &[1], 0.0)
            .expect("torque on");
    }
    let timing = Timing {
        return_delay_s: 0.0,
        ..Timing::new(baud)
    };
    Client::new(MockTransport::new(bus), timing)
}

async fn cycle(c: &mut Client<MockTransport>, k: u64) -> f64 {
    let phase = (k % 100) as f64 * 0.01;
    let goals = [(11, phase), (12, -phase), (13, 0.5 * phase), (14, 0.0)];
    c.sync_write_goal_positions_rad(&goals)
        .await
        .expect("sync write");
    let positions = c
        .fast_sync_read_positions_rad(&JOINTS)
        .await
        .expect("fast sync read");
    positions
        .iter()
        .map(|(_, p)| p.as_ref().copied().unwrap_or(f64::NAN))
        .sum()
}

fn bench(cr: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let mut c = client(1_000_000);
    let mut k = 0u64;
    cr.bench_function("cycle_4_joints_sync_write_fast_sync_read", |b| {
        b.iter(|| {
            k += 1;
            black_box(rt.block_on(cycle(&mut c, k)))
        })
    });

    // Host cost for the rate table: a median of plain timings.
    let mut samples: Vec<f64> = (0..2000)
        .map(|i| {
            let t = Instant::now();
            black_box(rt.block_on(cycle(&mut c, i)));
            t.elapsed().as_secs_f64()
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    let host_s = samples[samples.len() / 2];
    println!(
        "\nhost cost per cycle (median of 2000): {:.1} µs",
        host_s * 1e6
    );
    println!("| baud | wire time per cycle | max loop rate (wire + host) |");
    println!("|---|---|---|");
    for baud in [1_000_000, 2_000_000, 3_000_000, 4_000_000] {
        let mut c = client(baud);
        let t0 = c.transport().now_s();
        rt.block_on(cycle(&mut c, 1));
        let wire_s = c.transport().now_s() - t0;
        println!(
            "| {} Mbps | {:.1} µs | {:.0} Hz |",
            baud / 1_000_000,
            wire_s * 1e6,
            1.0 / (wire_s + host_s)
        );
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3)).sample_size(50);
    targets = bench
}
criterion_main!(benches);
