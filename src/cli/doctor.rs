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

use crate::airframe::Airframe;
use crate::config::Config;
use crate::core::CoreSettings;
use crate::core::inputs;
use crate::model::ArmModel;
use checks::Expectations;
pub use checks::IntegratorLoad;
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
    let (torque_id, _) = inputs::torque_source_message(settings.torque_source);
    let arm_kg: f64 = config.arm.links.iter().map(|l| l.mass_kg).sum();
    Ok(Expectations {
        streams: settings.required_streams(),
        torque_stream_id: torque_id,
        weight_n: (config.vehicle.mass_kg + arm_kg + config.arm.payload_kg)
            * config.vehicle.gravity_m_s2,
        motor_map: settings.motor_map(),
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
        integrator_load: integrator_load(config)?,
        landed_state: settings.swing_only_in_air,
    })
}

/// What the arm's static torque takes of PX4's and ArduPilot's rate integrators in a level
/// hover under this configuration: the torque at the home pose with the configured payload,
/// over the frame's unit torque under each project's mixer normalisation.
pub fn integrator_load(config: &Config) -> anyhow::Result<IntegratorLoad> {
    let airframe = Airframe::from_config(&config.vehicle)
        .context("the configuration's [vehicle] does not give an airframe")?;
    let g_body = [0.0, 0.0, config.vehicle.gravity_m_s2];
    let torque_nm =
        ArmModel::new(config).torque(&config.servos.home_pose_rad, config.arm.payload_kg, &g_body);
    Ok(IntegratorLoad::new(
        torque_nm,
        config.arm.payload_kg,
        &airframe.mixer_frame(config.vehicle.inertia_kg_m2),
    ))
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
    use mavlink::MessageData;
    use mavlink::dialects::ardupilotmega::{
        ACTUATOR_OUTPUT_STATUS_DATA, ATTITUDE_QUATERNION_DATA, HIGHRES_IMU_DATA,
        SERVO_OUTPUT_RAW_DATA,
    };

    #[test]
    fn the_default_configuration_expects_the_daemons_streams_and_a_valid_home() {
        let config = Config::default();
        let e = expectations(&config).unwrap();
        let ids: Vec<u32> = e.streams.iter().map(|s| s.message_id).collect();
        assert_eq!(
            ids,
            vec![
                ATTITUDE_QUATERNION_DATA::ID,
                ACTUATOR_OUTPUT_STATUS_DATA::ID
            ]
        );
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

    /// The doctor expects every stream the daemon requests: with the rates from HIGHRES_IMU,
    /// a vehicle that does not send it is not ready.
    #[test]
    fn a_highres_imu_rate_source_expects_highres_imu() {
        let mut config = Config::default();
        config.mavlink.rate_source = crate::config::RateSource::HighresImu;
        config.mavlink.torque_source = crate::config::TorqueSource::ServoOutputRaw;
        let e = expectations(&config).unwrap();
        let streams: Vec<(u32, &str)> = e.streams.iter().map(|s| (s.message_id, s.name)).collect();
        assert_eq!(
            streams,
            vec![
                (ATTITUDE_QUATERNION_DATA::ID, "ATTITUDE_QUATERNION"),
                (HIGHRES_IMU_DATA::ID, "HIGHRES_IMU"),
                (SERVO_OUTPUT_RAW_DATA::ID, "SERVO_OUTPUT_RAW")
            ]
        );
        assert_eq!(e.torque_stream_id, SERVO_OUTPUT_RAW_DATA::ID);
        assert_eq!(e.streams[1].rate_key, "mavlink.attitude_hz");
    }
}
