//! The client against the mock bus over the in-memory transport.

use dynamixel::client::{Client, ClientError};
use dynamixel::mock::MockBus;
use dynamixel::protocol::{BulkReadItem, ErrorCode};
use dynamixel::transaction::{ServoError, Timing};
use dynamixel::transport::MockTransport;
use dynamixel::xm430;

const IDS: [u8; 4] = [11, 12, 13, 14];

fn client(ids: &[u8]) -> Client<MockTransport> {
    Client::new(
        MockTransport::new(MockBus::new(ids, 1_000_000)),
        Timing::new(1_000_000),
    )
}

/// The servo, error code and alert bit of a servo's refusal; `None` for any other error.
fn refusal(e: &ClientError) -> Option<(u8, ErrorCode, bool)> {
    match e {
        ClientError::Servo {
            id,
            error: ServoError::Refused { code, alert },
        } => Some((*id, *code, *alert)),
        _ => None,
    }
}

#[tokio::test]
async fn ping_scan_and_typed_registers() {
    let mut c = client(&IDS);
    let info = c.ping(12).await.unwrap();
    assert_eq!(
        (info.model, info.firmware, info.alert),
        (1020, xm430::MOCK_FIRMWARE, false)
    );
    let found: Vec<u8> = c.scan().await.unwrap().iter().map(|f| f.0).collect();
    assert_eq!(found, IDS);
    assert!(matches!(
        c.ping(20).await,
        Err(ClientError::Servo {
            id: 20,
            error: ServoError::Timeout
        })
    ));
    assert_eq!(c.read_register(11, &xm430::MODEL).await.unwrap(), 1020);
    c.write_register(11, &xm430::RETURN_DELAY_TIME, 0)
        .await
        .unwrap();
    assert_eq!(
        c.read_register(11, &xm430::RETURN_DELAY_TIME)
            .await
            .unwrap(),
        0
    );
    assert!(matches!(
        c.write_register(11, &xm430::LED, 300).await,
        Err(ClientError::Value { .. })
    ));
}

#[tokio::test]
async fn refusals_are_typed() {
    let mut c = client(&IDS);
    c.set_torque(11, true).await.unwrap();
    let e = c
        .write_register(11, &xm430::OPERATING_MODE, 4)
        .await
        .unwrap_err();
    assert_eq!(refusal(&e), Some((11, ErrorCode::Access, false)), "{e}");
    let e = c
        .write_register(11, &xm430::GOAL_POSITION, 4096)
        .await
        .unwrap_err();
    assert_eq!(refusal(&e).map(|r| r.1), Some(ErrorCode::DataLimit), "{e}");
}

#[tokio::test]
async fn a_control_cycle_moves_the_joints_to_their_goals() {
    let mut c = client(&IDS);
    for id in IDS {
        c.write_register(id, &xm430::DRIVE_MODE, 4).await.unwrap();
        c.write_register(id, &xm430::PROFILE_VELOCITY, 200)
            .await
            .unwrap();
        c.write_register(id, &xm430::PROFILE_ACCELERATION, 50)
            .await
            .unwrap();
        c.set_torque(id, true).await.unwrap();
    }
    let goals = [(11, 0.4), (12, -1.0), (13, 1.0), (14, 0.0)];
    c.sync_write_goal_positions_rad(&goals).await.unwrap();
    let t = c.transport().now_s();
    c.transport_mut().advance_to(t + 0.1);
    let mid = c.fast_sync_read_positions_rad(&IDS).await.unwrap();
    assert!(
        mid[0].1.as_ref().unwrap() > &0.0 && mid[0].1.as_ref().unwrap() < &0.4,
        "{mid:?}"
    );
    c.transport_mut().advance_to(t + 0.3);
    let end = c.fast_sync_read_positions_rad(&IDS).await.unwrap();
    for ((id, got), (_, want)) in end.iter().zip(goals) {
        let got = got.as_ref().unwrap();
        assert!(
            (got - want).abs() <= xm430::RAD_PER_PULSE,
            "servo {id}: {got} vs {want}"
        );
    }
    let same = c.sync_read_positions_rad(&IDS).await.unwrap();
    assert_eq!(end, same);
    let moving = c.read_register(12, &xm430::MOVING).await.unwrap();
    assert_eq!(moving, 0);
}

#[tokio::test]
async fn a_bad_goal_sends_nothing() {
    let mut c = client(&IDS);
    c.set_torque(11, true).await.unwrap();
    let e = c
        .sync_write_goal_positions_rad(&[(11, 0.5), (12, f64::NAN)])
        .await
        .unwrap_err();
    assert!(matches!(e, ClientError::Unit(_)), "{e}");
    assert_eq!(
        c.transport()
            .bus()
            .servo(11)
            .unwrap()
            .get(&xm430::GOAL_POSITION),
        2048
    );
}

#[tokio::test]
async fn one_silent_servo_costs_only_its_own_reply() {
    let mut c = client(&IDS);
    c.transport_mut()
        .bus_mut()
        .servo_mut(13)
        .unwrap()
        .faults
        .disconnected = true;
    let out = c.sync_read(132, 4, &IDS).await.unwrap();
    assert!(
        out[0].1.is_ok() && out[1].1.is_ok() && out[3].1.is_ok(),
        "{out:?}"
    );
    assert_eq!(out[2], (13, Err(ServoError::Timeout)));
    let bulk = [
        BulkReadItem {
            id: 14,
            address: 0,
            length: 2,
        },
        BulkReadItem {
            id: 13,
            address: 0,
            length: 2,
        },
    ];
    let out = c.bulk_read(&bulk).await.unwrap();
    assert_eq!(out[0].1.as_ref().unwrap().data, 1020u16.to_le_bytes());
    assert_eq!(out[1].1, Err(ServoError::Timeout));
    let out = c.fast_bulk_read(&bulk[..1]).await.unwrap();
    assert_eq!(out[0].1.as_ref().unwrap().data, 1020u16.to_le_bytes());
}

#[tokio::test]
async fn velocity_and_current_goals_in_physical_units() {
    let mut c = client(&[1]);
    c.write_register(1, &xm430::OPERATING_MODE, 1)
        .await
        .unwrap();
    c.set_torque(1, true).await.unwrap();
    c.set_goal_velocity_rad_s(1, 2.0).await.unwrap();
    assert_eq!(
        c.read_register(1, &xm430::GOAL_VELOCITY).await.unwrap(),
        83,
        "2 rad/s = 83 × 0.229 rpm"
    );
    let t = c.transport().now_s();
    c.transport_mut().advance_to(t + 1.0);
    let v = c.present_velocity_rad_s(1).await.unwrap();
    assert!((v - 2.0).abs() < 0.02, "{v}");
    // Beyond the Velocity Limit (200 units ≈ 4.8 rad/s): the servo's Data Limit error.
    let e = c.set_goal_velocity_rad_s(1, 6.0).await.unwrap_err();
    assert_eq!(refusal(&e).map(|r| r.1), Some(ErrorCode::DataLimit), "{e}");
    c.set_goal_current_a(1, 0.538).await.unwrap();
    assert_eq!(c.read_register(1, &xm430::GOAL_CURRENT).await.unwrap(), 200);
    assert!(matches!(
        c.set_goal_current_a(1, f64::INFINITY).await,
        Err(ClientError::Unit(_))
    ));
}

#[tokio::test]
async fn status_return_level_one_needs_no_reply_to_writes() {
    let mut c = client(&[1]);
    c.write_register(1, &xm430::STATUS_RETURN_LEVEL, 1)
        .await
        .unwrap();
    c.timing_mut().status_return_level = 1;
    c.write_register(1, &xm430::LED, 1).await.unwrap();
    assert_eq!(c.read_register(1, &xm430::LED).await.unwrap(), 1);
}

#[tokio::test]
async fn reboot_clears_an_overload() {
    let mut c = client(&[1]);
    c.set_torque(1, true).await.unwrap();
    c.transport_mut()
        .bus_mut()
        .servo_mut(1)
        .unwrap()
        .inject_hardware_error(xm430::hardware_error::OVERLOAD);
    assert!(c.ping(1).await.unwrap().alert);
    assert_eq!(c.read_register(1, &xm430::TORQUE_ENABLE).await.unwrap(), 0);
    c.reboot(1).await.unwrap();
    assert!(!c.ping(1).await.unwrap().alert);
    assert_eq!(
        c.read_register(1, &xm430::HARDWARE_ERROR_STATUS)
            .await
            .unwrap(),
        0
    );
}
