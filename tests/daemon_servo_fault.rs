//! `aadc run`'s shell in-process against the mock servo bus on a pty and a rust-mavlink
//! autopilot peer over UDP: an overload injected into one servo while swinging must put the
//! daemon in the fault state (STATUSTEXT, AADC_STATE 3) and stop all goal writes.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use aadc::config::Config;
use aadc::shell::{RunOptions, run_until};
use dynamixel::mock::MockBus;
use dynamixel::mock::pty::{WallClock, serve_pty};
use mavlink::AsyncMavConnection as _;
use mavlink::dialects::ardupilotmega::{
    ACTUATOR_OUTPUT_STATUS_DATA, ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA, MavAutopilot,
    MavMessage, MavModeFlag, MavParamType, MavType, PARAM_SET_DATA,
};
use mavlink::{MavHeader, MavlinkVersion};
use tokio::time::{Instant, sleep};

/// Hardware Error Status bit of an overload.
const OVERLOAD: u8 = 0x20;

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn name(field: &mavlink::types::CharArray<10>) -> &str {
    field.to_str().unwrap_or("")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_overload_while_swinging_is_a_fault_that_stops_all_goal_writes() {
    let dir = std::env::temp_dir().join(format!("aadc-fault-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("ttyDXL");
    let bus = Arc::new(Mutex::new(MockBus::new(&[11, 12, 13, 14, 15], 1_000_000)));
    let _server = serve_pty(&link, bus.clone(), Arc::new(WallClock::new())).unwrap();

    let port = free_udp_port();
    // The mock shares a busy test machine: give its replies more time than a real bus needs.
    let mut config = Config::default();
    config.servos.read_timeout_ms = 50;
    let options = RunOptions {
        config,
        log_dir: dir.join("logs"),
        mavlink_url: format!("udpin:127.0.0.1:{port}"),
        servo_path: link.to_string_lossy().into_owned(),
        tlog: aadc::shell::TlogTarget::Off,
    };
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let daemon = tokio::spawn(run_until(options, async {
        let _ = stop_rx.await;
    }));

    let mut peer = mavlink::connect_async::<MavMessage>(&format!("udpout:127.0.0.1:{port}"))
        .await
        .unwrap();
    peer.set_protocol_version(MavlinkVersion::V2);
    let peer = Arc::new(peer);
    let header = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };

    // The autopilot: heartbeat at 1 Hz, attitude and outputs at 100 Hz.
    let streams = {
        let peer = peer.clone();
        tokio::spawn(async move {
            for k in 0u32.. {
                if k % 100 == 0 {
                    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                        mavtype: MavType::MAV_TYPE_HEXAROTOR,
                        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                        base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
                        ..Default::default()
                    });
                    let _ = peer.send(&header, &hb).await;
                }
                let ms = 1000 + 10 * k;
                let att = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                    time_boot_ms: ms,
                    q1: 1.0,
                    ..Default::default()
                });
                // An imbalance whose direction turns, so the arm keeps moving while it swings.
                let phase = 0.5 * f64::from(k) * 0.01;
                let mut actuator = [0.0f32; 32];
                for (u, deg) in actuator
                    .iter_mut()
                    .zip([90.0f64, -90.0, -30.0, 150.0, 30.0, -150.0])
                {
                    // PX4's pulse in µs (the paper vehicle: linear in rotor speed).
                    *u =
                        (1000.0 + 1000.0 * (0.77 + 0.03 * (deg.to_radians() - phase).cos())) as f32;
                }
                let act = MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
                    time_usec: u64::from(ms) * 1000,
                    active: 6,
                    actuator,
                });
                let _ = peer.send(&header, &act).await;
                let _ = peer.send(&header, &att).await;
                sleep(Duration::from_millis(10)).await;
            }
        })
    };

    let state_is = |peer: Arc<mavlink::AsyncConnection<MavMessage>>,
                    want: f32,
                    within: Duration| async move {
        let deadline = Instant::now() + within;
        let mut texts = Vec::new();
        while Instant::now() < deadline {
            let Ok(Ok((_, msg))) =
                tokio::time::timeout(Duration::from_millis(200), peer.recv()).await
            else {
                continue;
            };
            match msg {
                MavMessage::NAMED_VALUE_FLOAT(v)
                    if name(&v.name) == "AADC_STATE" && v.value == want =>
                {
                    return (true, texts);
                }
                MavMessage::STATUSTEXT(s) => texts.push(s.text.to_str().unwrap_or("").to_string()),
                _ => {}
            }
        }
        (false, texts)
    };

    // Idle first (AADC_ENABLE = 0), then enabled: active.
    assert!(
        state_is(peer.clone(), 0.0, Duration::from_secs(20)).await.0,
        "daemon never idle"
    );
    let enable = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 1.0,
        target_system: 1,
        target_component: 191,
        param_id: "AADC_ENABLE".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    peer.send(&header, &enable).await.unwrap();
    assert!(
        state_is(peer.clone(), 1.0, Duration::from_secs(5)).await.0,
        "never active"
    );
    let goals = |bus: &Mutex<MockBus>| -> Vec<f64> {
        let bus = bus.lock().unwrap();
        [11, 12, 13, 14]
            .iter()
            .map(|id| bus.servo(*id).unwrap().goal_position_rad())
            .collect()
    };
    sleep(Duration::from_secs(1)).await;
    let before = goals(&bus);
    sleep(Duration::from_millis(500)).await;
    assert_ne!(
        goals(&bus),
        before,
        "the arm should be moving while it swings"
    );

    bus.lock()
        .unwrap()
        .servo_mut(12)
        .unwrap()
        .inject_hardware_error(OVERLOAD);
    let (fault, texts) = state_is(peer.clone(), 3.0, Duration::from_secs(3)).await;
    assert!(
        fault,
        "no fault state after the overload; STATUSTEXT: {texts:?}"
    );
    let (_, more) = state_is(peer.clone(), -1.0, Duration::from_millis(300)).await;
    let all: Vec<&String> = texts.iter().chain(&more).collect();
    assert!(
        all.iter()
            .any(|t| t.contains("-> fault") && t.contains("servo 12")),
        "STATUSTEXT: {all:?}"
    );

    // Hold: no servo gets a new goal from now on.
    let held = goals(&bus);
    sleep(Duration::from_secs(1)).await;
    assert_eq!(goals(&bus), held, "goals changed in the fault state");

    streams.abort();
    stop_tx.send(()).unwrap();
    daemon.await.unwrap().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
