//! The mock served on a real pty, driven by the independent `dynamixel2` crate and by this
//! crate's own client over `tokio-serial` (as the daemon opens a U2D2).

use dynamixel::client::{Client, ClientError};
use dynamixel::mock::MockBus;
use dynamixel::mock::pty::{PtyServer, WallClock, serve_pty};
use dynamixel::transaction::{ServoError, Timing};
use dynamixel::xm430;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

const BAUD: u32 = 1_000_000;

fn serve(name: &str, ids: &[u8]) -> (PtyServer, Arc<Mutex<MockBus>>, PathBuf) {
    let link = std::env::temp_dir().join(format!("dxl-test-{}-{name}", std::process::id()));
    let bus = Arc::new(Mutex::new(MockBus::new(ids, BAUD)));
    let server = serve_pty(&link, bus.clone(), Arc::new(WallClock::new())).unwrap();
    (server, bus, link)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dynamixel2_crate_drives_the_mock() {
    let (server, bus, link) = serve("d2", &[11, 12, 13, 14]);
    let result = tokio::task::spawn_blocking(move || {
        let mut d2 = dynamixel2::Bus::open(&link, BAUD).unwrap();
        let ping = d2.ping(12).unwrap();
        assert_eq!((ping.motor_id, ping.data.model), (12, xm430::MODEL_NUMBER));
        let scan: Vec<u8> = d2
            .scan()
            .unwrap()
            .into_iter()
            .map(|r| r.unwrap().motor_id)
            .collect();
        assert_eq!(scan, [11, 12, 13, 14]);
        assert_eq!(d2.read_u16(11, xm430::MODEL.address).unwrap().data, 1020);
        d2.write_u8(11, xm430::RETURN_DELAY_TIME.address, 0)
            .unwrap();
        assert_eq!(
            d2.read_u8(11, xm430::RETURN_DELAY_TIME.address)
                .unwrap()
                .data,
            0
        );
        d2.write_u8(11, xm430::TORQUE_ENABLE.address, 1).unwrap();
        // EEPROM write with torque on: error 7.
        let err = d2
            .write_u8(11, xm430::OPERATING_MODE.address, 4)
            .unwrap_err();
        match err {
            dynamixel2::TransferError::ReadError(dynamixel2::ReadError::MotorError(e)) => {
                assert_eq!(e.error_number(), 7)
            }
            other => panic!("expected a motor error, got {other:?}"),
        }
        for id in [12, 13, 14] {
            d2.write_u8(id, xm430::TORQUE_ENABLE.address, 1).unwrap();
        }
        let goals = [(11u8, 1800u32), (12, 2300), (13, 2048), (14, 3000)];
        let data: Vec<_> = goals
            .iter()
            .map(|&(motor_id, data)| dynamixel2::instructions::SyncWriteData { motor_id, data })
            .collect();
        d2.sync_write_u32(xm430::GOAL_POSITION.address, &data)
            .unwrap();
        std::thread::sleep(Duration::from_millis(600));
        let ids: Vec<u8> = goals.iter().map(|g| g.0).collect();
        let got: Vec<(u8, u32)> = d2
            .sync_read_u32(&ids, xm430::PRESENT_POSITION.address)
            .unwrap()
            .into_iter()
            .map(|r| (r.motor_id, r.data))
            .collect();
        assert_eq!(got, goals);
        d2.reboot(11).unwrap();
        std::thread::sleep(Duration::from_millis(5));
        assert_eq!(
            d2.read_u8(11, xm430::TORQUE_ENABLE.address).unwrap().data,
            0
        );
    })
    .await;
    drop(server);
    result.unwrap();
    let bus = bus.lock().unwrap();
    assert!((bus.servo(12).unwrap().present_position_rad() - xm430::raw_to_rad(2300)).abs() < 1e-9);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn own_client_over_tokio_serial_on_the_pty() {
    let (server, bus, link) = serve("own", &[11, 12, 13, 14]);
    let port =
        tokio_serial::SerialStream::open(&tokio_serial::new(link.to_string_lossy(), BAUD)).unwrap();
    // A pty on a loaded test machine is slower than a U2D2: a wide margin.
    let mut c = Client::new(
        port,
        Timing {
            margin_s: 0.15,
            ..Timing::new(BAUD)
        },
    );
    assert_eq!(c.ping(11).await.unwrap().model, 1020);
    let found: Vec<u8> = c.scan().await.unwrap().into_iter().map(|f| f.0).collect();
    assert_eq!(found, [11, 12, 13, 14]);
    for id in [11, 12, 13, 14] {
        c.set_torque(id, true).await.unwrap();
    }
    c.sync_write_goal_positions_rad(&[(11, 0.5), (12, -0.5), (13, 0.25), (14, 0.0)])
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(600)).await;
    let pos = c
        .fast_sync_read_positions_rad(&[11, 12, 13, 14])
        .await
        .unwrap();
    for ((_, got), want) in pos.iter().zip([0.5, -0.5, 0.25, 0.0]) {
        assert!((got.as_ref().unwrap() - want).abs() <= xm430::RAD_PER_PULSE);
    }
    // A reply later than the wait is that servo's timeout, and it does not leak into the
    // next transaction.
    bus.lock()
        .unwrap()
        .servo_mut(12)
        .unwrap()
        .faults
        .extra_delay_s = 0.6;
    let out = c
        .sync_read(xm430::PRESENT_POSITION.address, 4, &[11, 12, 13])
        .await
        .unwrap();
    assert!(out[0].1.is_ok(), "{out:?}");
    assert_eq!(out[1].1, Err(ServoError::Timeout));
    bus.lock()
        .unwrap()
        .servo_mut(12)
        .unwrap()
        .faults
        .extra_delay_s = 0.0;
    tokio::time::sleep(Duration::from_millis(700)).await;
    let model = c.read_register(13, &xm430::MODEL).await.unwrap();
    assert_eq!(model, 1020);
    let e = c.write_register(12, &xm430::ID, 3).await.unwrap_err();
    assert!(matches!(e, ClientError::Servo { id: 12, .. }), "{e}");
    drop(server);
}
