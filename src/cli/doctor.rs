//! `aadc doctor`: checks the autopilot link and the servo bus and says, in plain words, what is
//! wrong and how to fix it. The I/O side (`gather_*`) only gathers observations; `checks`
//! judges them, so every judgement is a pure, tested function.

mod checks;
mod findings;
mod gather_bus;
mod gather_link;
mod link_recorder;
mod observations;
mod timing;

use std::path::PathBuf;

use anyhow::Context as _;

use crate::config::Config;
use crate::core::CoreSettings;
use crate::core::settings::torque_source_message;
use crate::model::ArmModel;
use checks::{Expectations, ExpectedStream};
use observations::{HomePose, Observations};

/// Arguments of `aadc doctor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file (TOML, as `aadc config` prints); the built-in default without it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Autopilot link, overriding the configuration (udpin:, udpout:, tcpout:, serial:PORT:BAUD).
    #[arg(long, value_name = "URL")]
    pub mavlink: Option<String>,
    /// Servo bus device, overriding the configuration.
    #[arg(long, value_name = "PATH")]
    pub servo: Option<String>,
}

/// Runs `aadc doctor`: prints the findings, and fails unless the vehicle is ready to fly.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let expect = expectations(&config)?;
    let url = args.mavlink.unwrap_or_else(|| config.mavlink.url.clone());
    let servo_path = args.servo.unwrap_or_else(|| config.servos.path.clone());
    println!(
        "aadc doctor: autopilot on {url}, servos on {servo_path} at {} baud",
        expect.servo_baud
    );
    // Two workers: the bus probe must not delay the link's arrival timestamps.
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let (link, bus) = runtime.block_on(async {
        let bus = tokio::spawn({
            let (path, baud, ids) = (
                servo_path.clone(),
                expect.servo_baud,
                expect.servo_ids.clone(),
            );
            async move { gather_bus::gather(&path, baud, &ids).await }
        });
        let link = gather_link::gather(&url, config.mavlink.component_id, &expect).await;
        (link, bus.await)
    });
    let bus = bus.context("the servo probe stopped unexpectedly")?;
    let seen = Observations {
        link,
        bus,
        home: home_pose(&config),
    };
    let findings = checks::diagnose(&expect, &seen);
    print!("{}", findings::render(&findings));
    if findings::ready(&findings) {
        Ok(())
    } else {
        anyhow::bail!("not ready to fly")
    }
}

/// What a ready vehicle looks like under this configuration: the streams and rates the daemon
/// requests, its airframe, weight, failsafe timeout and servos.
fn expectations(config: &Config) -> anyhow::Result<Expectations> {
    let settings = CoreSettings::from_config(config)
        .context("the configuration does not give the daemon's settings")?;
    let (torque_id, torque_name) = torque_source_message(settings.torque_source);
    let arm_kg: f64 = config.arm.links.iter().map(|l| l.mass_kg).sum();
    Ok(Expectations {
        streams: vec![
            ExpectedStream {
                message_id: 31,
                name: "ATTITUDE_QUATERNION",
                rate_hz: settings.attitude_hz,
                rate_key: "mavlink.attitude_hz",
            },
            ExpectedStream {
                message_id: torque_id,
                name: torque_name,
                rate_hz: settings.actuator_hz,
                rate_key: "mavlink.actuator_hz",
            },
        ],
        torque_stream_id: torque_id,
        weight_n: (config.vehicle.mass_kg + arm_kg + config.arm.payload_kg)
            * config.vehicle.gravity_m_s2,
        airframe: settings.airframe,
        failsafe_timeout_s: settings.failsafe_timeout_s,
        servo_ids: settings
            .joint_ids
            .iter()
            .copied()
            .chain([settings.gripper_id])
            .collect(),
        servo_model_number: dynamixel::xm430::MODEL_NUMBER,
        servo_baud: config.servos.baud,
    })
}

/// The configured home pose on the arm model.
fn home_pose(config: &Config) -> HomePose {
    let q = config.servos.home_pose_rad;
    let coms = ArmModel::new(config).link_coms(&q);
    HomePose {
        q_rad: q,
        q_min_rad: config.arm.q_min_rad,
        q_max_rad: config.arm.q_max_rad,
        link_com_z_m: coms.map(|c| c[2]),
        d_s_m: config.solver.d_s_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_configuration_expects_the_daemons_streams_and_a_valid_home() {
        let config = Config::default();
        let e = expectations(&config).unwrap();
        let ids: Vec<u32> = e.streams.iter().map(|s| s.message_id).collect();
        assert_eq!(ids, vec![31, 375]);
        assert_eq!(e.servo_ids, vec![11, 12, 13, 14, 15]);
        // method.md: 2.65 kg vehicle, 0.702 kg arm, 0.4 kg payload.
        assert!(
            (e.weight_n - 3.752 * 9.81).abs() < 0.02 * 9.81,
            "{}",
            e.weight_n
        );
        let home = home_pose(&config);
        let f = checks::diagnose_home(&home);
        assert!(findings::ready(&f), "{f:?}");
    }
}
