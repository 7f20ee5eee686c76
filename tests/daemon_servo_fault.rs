//! `aadc run`'s shell in-process against the mock servo bus on a pty and a rust-mavlink
//! autopilot peer over UDP: an overload injected into one servo while swinging must put the
//! daemon in the fault state (STATUSTEXT, AADC_STATE 3) and stop all goal writes; an
//! input-voltage alarm (torque on) must not: a warning (STATUSTEXT, AADC_SWARN) while the arm
//! keeps swinging, said again when it clears; servos that refuse a read across the control
//! table's undefined 66-67 still have a reboot (torque off) seen as a fault in time.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use aadc::config::Config;
use aadc::shell::{RunOptions, run_until};
use dynamixel::mock::MockBus;
use dynamixel::mock::pty::{BusClock as _, WallClock, serve_pty};
use dynamixel::xm430::hardware_error::{INPUT_VOLTAGE, OVERLOAD};
use mavlink::AsyncMavConnection as _;
use mavlink::dialects::ardupilotmega::{
    ACTUATOR_OUTPUT_STATUS_DATA, ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA, MavAutopilot,
    MavMessage, MavModeFlag, MavParamType, MavType, PARAM_SET_DATA,
};
use mavlink::{MavHeader, MavlinkVersion};
use tokio::time::{Instant, sleep};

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

type Peer = Arc<mavlink::AsyncConnection<MavMessage>>;

/// A fault a loaded machine gives before anything is injected: the mock held off the CPU.
fn held_off(statustext: &str) -> bool {
    statustext.contains("stopped answering") || statustext.contains("not following")
}

/// `aadc run` swinging against the mock bus and the autopilot peer.
struct Swinging {
    bus: Arc<Mutex<MockBus>>,
    peer: Peer,
    streams: tokio::task::JoinHandle<()>,
    stop_tx: tokio::sync::oneshot::Sender<()>,
    daemon: tokio::task::JoinHandle<anyhow::Result<()>>,
    dir: std::path::PathBuf,
    clock: WallClock,
    _server: dynamixel::mock::pty::PtyServer,
}

/// Waits up to `within` for the NAMED_VALUE_FLOAT `name` at `want`; returns whether it came
/// and the STATUSTEXTs meanwhile.
async fn value_is(
    peer: &Peer,
    name_wanted: &str,
    want: f32,
    within: Duration,
) -> (bool, Vec<String>) {
    let deadline = Instant::now() + within;
    let mut texts = Vec::new();
    while Instant::now() < deadline {
        let Ok(Ok((_, msg))) = tokio::time::timeout(Duration::from_millis(200), peer.recv()).await
        else {
            continue;
        };
        match msg {
            MavMessage::NAMED_VALUE_FLOAT(v) if name(&v.name) == name_wanted && v.value == want => {
                return (true, texts);
            }
            MavMessage::STATUSTEXT(s) => texts.push(s.text.to_str().unwrap_or("").to_string()),
            _ => {}
        }
    }
    (false, texts)
}

async fn state_is(peer: &Peer, want: f32, within: Duration) -> (bool, Vec<String>) {
    value_is(peer, "AADC_STATE", want, within).await
}

/// The joints' goals in the mock, rad.
fn goals(bus: &Mutex<MockBus>) -> Vec<f64> {
    let bus = bus.lock().unwrap();
    [11, 12, 13, 14]
        .iter()
        .map(|id| bus.servo(*id).unwrap().goal_position_rad())
        .collect()
}

impl Swinging {
    /// The daemon up, enabled and swinging, its arm moving.
    async fn start(tag: &str) -> Swinging {
        Swinging::start_on(tag, MockBus::new(&[11, 12, 13, 14, 15], 1_000_000)).await
    }

    /// The same on `bus`.
    async fn start_on(tag: &str, bus: MockBus) -> Swinging {
        let dir = std::env::temp_dir().join(format!("aadc-fault-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("ttyDXL");
        let bus = Arc::new(Mutex::new(bus));
        let clock = WallClock::new();
        let server = serve_pty(&link, bus.clone(), Arc::new(clock)).unwrap();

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
                        *u = (1000.0 + 1000.0 * (0.77 + 0.03 * (deg.to_radians() - phase).cos()))
                            as f32;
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

        // Idle first (AADC_ENABLE = 0), then enabled: active.
        let (idle, texts) = state_is(&peer, 0.0, Duration::from_secs(20)).await;
        assert!(idle, "daemon never idle; STATUSTEXT: {texts:?}");
        let set_enable = |value: f32| {
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: value,
                target_system: 1,
                target_component: 191,
                param_id: "AADC_ENABLE".into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            })
        };
        // The mock answers from a thread of this test process: on a machine loaded enough to
        // hold that thread (or the daemon's servo task) off the CPU for 0.1 s, the daemon
        // rightly faults on the silence, or on a servo behind its goal, before anything is
        // injected. That is no part of what is tested here, so start-up
        // clears such a fault the documented way (AADC_ENABLE 0 once the servos answer) and
        // tries again; anything else, or three such faults, fails.
        let mut seen = Vec::new();
        for _attempt in 0..3 {
            peer.send(&header, &set_enable(1.0)).await.unwrap();
            let (active, texts) = state_is(&peer, 1.0, Duration::from_secs(5)).await;
            seen.extend(texts);
            if active {
                let (_, texts) = state_is(&peer, -1.0, Duration::from_secs(1)).await;
                seen.extend(texts);
                let before = goals(&bus);
                let (_, texts) = state_is(&peer, -1.0, Duration::from_millis(500)).await;
                seen.extend(texts);
                let moved = goals(&bus) != before;
                let starved = seen.iter().any(|t| held_off(t));
                if moved && !starved {
                    return Swinging {
                        bus,
                        peer,
                        streams,
                        stop_tx,
                        daemon,
                        dir,
                        clock,
                        _server: server,
                    };
                }
                assert!(
                    starved,
                    "the arm should be moving while it swings; STATUSTEXT: {seen:?}"
                );
            }
            assert!(
                seen.iter().any(|t| held_off(t)),
                "never active; STATUSTEXT: {seen:?}"
            );
            eprintln!("the mock was held off the CPU, starting again: {seen:?}");
            seen.clear();
            peer.send(&header, &set_enable(0.0)).await.unwrap();
            let (idle, texts) = state_is(&peer, 0.0, Duration::from_secs(5)).await;
            assert!(idle, "the fault did not clear; STATUSTEXT: {texts:?}");
        }
        panic!("the mock was held off the CPU three times");
    }

    async fn stop(self) {
        self.streams.abort();
        self.stop_tx.send(()).unwrap();
        self.daemon.await.unwrap().unwrap();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_overload_while_swinging_is_a_fault_that_stops_all_goal_writes() {
    let f = Swinging::start("overload").await;
    f.bus
        .lock()
        .unwrap()
        .servo_mut(12)
        .unwrap()
        .inject_hardware_error(OVERLOAD);
    let (fault, texts) = state_is(&f.peer, 3.0, Duration::from_secs(3)).await;
    assert!(
        fault,
        "no fault state after the overload; STATUSTEXT: {texts:?}"
    );
    // The overload is named: as the fault's cause, or, when a loaded machine let the servo
    // fall behind its goal first ("not following"), as the cause the next health read finds.
    let (_, more) = state_is(&f.peer, -1.0, Duration::from_millis(1000)).await;
    let all: Vec<&String> = texts.iter().chain(&more).collect();
    assert!(
        all.iter().any(|t| t.contains("-> fault")),
        "STATUSTEXT: {all:?}"
    );
    assert!(
        all.iter().any(|t| t.contains("servo 12 off: overload")),
        "STATUSTEXT: {all:?}"
    );

    // Hold: no servo gets a new goal from now on.
    let held = goals(&f.bus);
    sleep(Duration::from_secs(1)).await;
    assert_eq!(goals(&f.bus), held, "goals changed in the fault state");
    f.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_input_voltage_alarm_while_swinging_is_a_warning_and_the_arm_swings_on() {
    let f = Swinging::start("voltage").await;
    f.bus
        .lock()
        .unwrap()
        .servo_mut(12)
        .unwrap()
        .inject_hardware_error(INPUT_VOLTAGE);
    let (warned, texts) = value_is(&f.peer, "AADC_SWARN", 1.0, Duration::from_secs(3)).await;
    assert!(
        warned,
        "no AADC_SWARN 1 after the alarm; STATUSTEXT: {texts:?}"
    );
    let (_, more) = value_is(&f.peer, "", 0.0, Duration::from_millis(500)).await;
    let all: Vec<&String> = texts.iter().chain(&more).collect();
    assert!(
        all.iter()
            .any(|t| t == &"AADC: servo 12 voltage warning: swinging on"),
        "STATUSTEXT: {all:?}"
    );
    assert!(
        !all.iter().any(|t| t.contains("-> fault")),
        "STATUSTEXT: {all:?}"
    );
    // Still swinging: active, the goals still moving.
    assert!(
        state_is(&f.peer, 1.0, Duration::from_secs(1)).await.0,
        "not active"
    );
    let before = goals(&f.bus);
    sleep(Duration::from_millis(500)).await;
    assert_ne!(goals(&f.bus), before, "the arm stopped swinging");
    // The alarm goes: the warning is said to have cleared.
    f.bus
        .lock()
        .unwrap()
        .servo_mut(12)
        .unwrap()
        .clear_hardware_error(INPUT_VOLTAGE);
    let (cleared, texts) = value_is(&f.peer, "AADC_SWARN", 0.0, Duration::from_secs(3)).await;
    assert!(cleared, "AADC_SWARN stayed; STATUSTEXT: {texts:?}");
    let (_, more) = value_is(&f.peer, "", 0.0, Duration::from_millis(300)).await;
    assert!(
        texts
            .iter()
            .chain(&more)
            .any(|t| t == "AADC: servo 12 warning cleared"),
        "STATUSTEXT: {texts:?} {more:?}"
    );
    assert!(
        state_is(&f.peer, 1.0, Duration::from_secs(1)).await.0,
        "not active"
    );
    f.stop().await;
}

/// Servos that refuse a read across the undefined 66-67 (as ROBOTIS's e-manual allows the
/// Access error for): start-up finds it and the daemon reads Torque Enable and Hardware Error
/// Status apart, so a servo that reboots mid-swing (torque off, no error left) is still a
/// fault within the README's bound (a health period and two cycles, 0.3 s at worst; given
/// 1 s here for a loaded test machine, still short of the follow watch's 2 s), by its cause.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reboot_on_servos_that_refuse_the_health_block_is_a_fault_in_time() {
    let mut bus = MockBus::new(&[11, 12, 13, 14, 15], 1_000_000);
    for id in [11, 12, 13, 14, 15] {
        bus.servo_mut(id).unwrap().faults.strict_reads = true;
    }
    let f = Swinging::start_on("strict", bus).await;
    {
        let mut bus = f.bus.lock().unwrap();
        let now_s = f.clock.now_s();
        bus.servo_mut(12).unwrap().reboot(now_s);
    }
    let rebooted = Instant::now();
    let (fault, texts) = state_is(&f.peer, 3.0, Duration::from_secs(3)).await;
    let late = rebooted.elapsed();
    assert!(
        fault,
        "no fault state after the reboot; STATUSTEXT: {texts:?}"
    );
    assert!(
        late < Duration::from_secs(1),
        "fault {late:?} after the reboot; STATUSTEXT: {texts:?}"
    );
    let (_, more) = state_is(&f.peer, -1.0, Duration::from_millis(300)).await;
    let all: Vec<&String> = texts.iter().chain(&more).collect();
    assert!(
        all.iter()
            .any(|t| t.contains("-> fault") && t.contains("servo 12 torque off")),
        "STATUSTEXT: {all:?}"
    );
    assert!(
        !all.iter().any(|t| t.contains("refuses health read")),
        "STATUSTEXT: {all:?}"
    );
    f.stop().await;
}
