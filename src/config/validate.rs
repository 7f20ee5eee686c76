//! Range and consistency checks of a parsed configuration.
//!
//! Every command loads its configuration through these checks, so a value `aadc config`
//! accepts is one `aadc run` and `aadc sim` accept too. Beyond sign and finiteness, each
//! physical quantity must lie in a plausible range (a multirotor that can carry a small arm,
//! an arm the XM430 servos can move): a typo such as `payload_kg = 1e30` or
//! `rotor_thrust_coeff = 1e-300` fails here, with the key, the range and why, instead of
//! flying a model that makes no sense. Values the daemon also takes as MAVLink parameters
//! use the parameter's range, the one table in `core::params`.

use super::Config;
use crate::core::params::{self, ParamSpec};
use crate::numfmt::compact;
use dynamixel::xm430::Valid;
use std::f64::consts::TAU;

/// One failed check: the dotted key, what was expected, what was found.
#[derive(Debug)]
pub(super) struct Violation {
    pub key: String,
    pub expected: String,
    pub got: String,
}

type Check = Result<(), Violation>;

/// The XM430-W350's no-load speed at 12 V (46 rpm, e-Manual), rad/s.
const XM430_NO_LOAD_SPEED_RAD_S: f64 = 46.0 * TAU / 60.0;

fn fail(key: impl Into<String>, expected: impl Into<String>, got: impl std::fmt::Display) -> Check {
    Err(Violation {
        key: key.into(),
        expected: expected.into(),
        got: got.to_string(),
    })
}

fn finite(key: &str, v: f64) -> Check {
    if v.is_finite() {
        Ok(())
    } else {
        fail(key, "a finite number", v)
    }
}

/// `lo <= v <= hi` (in `unit`); `why` says where the range comes from.
fn within(key: &str, v: f64, (lo, hi): (f64, f64), unit: &str, why: &str) -> Check {
    if v.is_finite() && lo <= v && v <= hi {
        Ok(())
    } else {
        fail(
            key,
            format!("{}..={} {unit} ({why})", compact(lo), compact(hi)),
            compact(v),
        )
    }
}

/// `0 < v <= hi` (in `unit`); `why` says where the bound comes from.
fn positive_up_to(key: &str, v: f64, hi: f64, unit: &str, why: &str) -> Check {
    if v.is_finite() && 0.0 < v && v <= hi {
        Ok(())
    } else {
        fail(
            key,
            format!("a number > 0 and <= {} {unit} ({why})", compact(hi)),
            compact(v),
        )
    }
}

/// Within the range of the MAVLink parameter `name`, which takes over this value at run time.
fn within_param(key: &str, v: f64, name: &str, unit: &str) -> Check {
    let spec: &ParamSpec = &params::PARAMS[params::index_of(name).expect("a parameter name")];
    within(
        key,
        v,
        (f64::from(spec.min), f64::from(spec.max)),
        unit,
        &format!("the range of the parameter {name}, which takes this value over"),
    )
}

/// A length in the vehicle's frame: no part of the arm or vehicle is 2 m from the centre.
fn length(key: &str, v: f64) -> Check {
    within(
        key,
        v,
        (-2.0, 2.0),
        "m",
        "a part of a multirotor-carried arm",
    )
}

/// An angle of a joint or frame, at most one turn either way.
fn angle(key: &str, v: f64) -> Check {
    within(key, v, (-TAU, TAU), "rad", "at most one turn either way")
}

fn positive(key: &str, v: f64, unit: &str) -> Check {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        fail(key, format!("a positive number ({unit})"), v)
    }
}

fn each(key: &str, values: &[f64], check: impl Fn(&str, f64) -> Check) -> Check {
    values
        .iter()
        .enumerate()
        .try_for_each(|(i, &v)| check(&format!("{key}[{i}]"), v))
}

/// Every entry equal to the first: the daemon uses one weight for the whole diagonal.
fn one_value(key: &str, values: &[f64]) -> Check {
    match values.iter().position(|v| *v != values[0]) {
        None => Ok(()),
        Some(i) => fail(
            format!("{key}[{i}]"),
            format!(
                "{} like {key}[0] (the daemon uses one weight for the whole diagonal)",
                compact(values[0])
            ),
            compact(values[i]),
        ),
    }
}

/// Runs every check, returning the first violation.
pub(super) fn check(c: &Config) -> Check {
    vehicle(c)?;
    arm(c)?;
    solver(c)?;
    for (k, name) in ["AADC_ESO_W_R", "AADC_ESO_W_P", "AADC_ESO_W_Y"]
        .iter()
        .enumerate()
    {
        let key = format!("observer.bandwidth_rad_s[{k}]");
        within_param(&key, c.observer.bandwidth_rad_s[k], name, "rad/s")?;
    }
    mavlink(c)?;
    servos(c)?;
    daemon(c)
}

fn vehicle(c: &Config) -> Check {
    let v = &c.vehicle;
    const MULTIROTOR: &str = "a multirotor that can carry a small arm";
    within("vehicle.mass_kg", v.mass_kg, (0.1, 200.0), "kg", MULTIROTOR)?;
    each("vehicle.inertia_kg_m2", &v.inertia_kg_m2, |k, x| {
        within(k, x, (1e-5, 500.0), "kg·m²", MULTIROTOR)
    })?;
    within(
        "vehicle.gravity_m_s2",
        v.gravity_m_s2,
        (1.0, 25.0),
        "m/s²",
        "a surface gravity between the Moon's and Jupiter's",
    )?;
    within(
        "vehicle.rotor_arm_m",
        v.rotor_arm_m,
        (0.02, 2.0),
        "m",
        MULTIROTOR,
    )?;
    within(
        "vehicle.rotor_thrust_coeff",
        v.rotor_thrust_coeff,
        (1e-10, 1e-2),
        "N/(rad/s)²",
        "propellers from a 30 g micro quadrotor's to a heavy lifter's",
    )?;
    within(
        "vehicle.rotor_drag_coeff_m",
        v.rotor_drag_coeff_m,
        (0.0, 0.2),
        "m",
        "a propeller's drag torque per thrust",
    )?;
    within(
        "vehicle.motor_lag_s",
        v.motor_lag_s,
        (0.0, 1.0),
        "s",
        "an electric motor's time constant",
    )?;
    within(
        "vehicle.motor_speed_max_rad_s",
        v.motor_speed_max_rad_s,
        (10.0, 10_000.0),
        "rad/s",
        "a propeller motor's full speed",
    )?;
    layout(v)?;
    outputs(c)
}

/// The rotors the layout keys make, checked where the daemon and the simulation build them.
fn layout(v: &super::VehicleConfig) -> Check {
    use crate::airframe::geometry::{self, GeometryError};
    let Err(e) = geometry::vehicle_rotors(v) else {
        return Ok(());
    };
    let (key, expected) = match &e {
        GeometryError::BadArm(_) => ("vehicle.rotor_arm_m", "a positive arm length"),
        GeometryError::RotorsWithNamedLayout => (
            "vehicle.rotors",
            "no [[vehicle.rotors]] unless airframe = \"custom\"",
        ),
        GeometryError::TooFewRotors(_)
        | GeometryError::TooManyRotors(_)
        | GeometryError::BadPosition { .. } => {
            ("vehicle.rotors", "4 to 8 rotors at finite positions")
        }
        GeometryError::Rank { .. } => (
            if v.rotors.is_empty() {
                "vehicle.rotor_drag_coeff_m"
            } else {
                "vehicle.rotors"
            },
            "rotors that can make thrust, roll, pitch and yaw torque independently",
        ),
    };
    fail(key, expected, e)
}

/// The channel map and the thrust curve, as `crate::thrust_model` checks them.
fn outputs(c: &Config) -> Check {
    let v = &c.vehicle;
    // The layout passed its own check above.
    let motors = crate::airframe::geometry::vehicle_rotors(v).map_or(0, |r| r.len());
    crate::thrust_model::check_output_channels(&v.output_channels, motors)
        .and_then(|()| crate::thrust_model::check_thrust_model(v, motors))
        .map_err(|e| Violation {
            key: e.key,
            expected: e.expected,
            got: e.got,
        })
}

fn arm(c: &Config) -> Check {
    let a = &c.arm;
    each("arm.mount_m", &a.mount_m, length)?;
    each("arm.payload_point_m", &a.payload_point_m, length)?;
    within_param("arm.payload_kg", a.payload_kg, "AADC_LOAD_KG", "kg")?;
    for j in 0..4 {
        let (lo, hi) = (a.q_min_rad[j], a.q_max_rad[j]);
        angle(&format!("arm.q_min_rad[{j}]"), lo)?;
        angle(&format!("arm.q_max_rad[{j}]"), hi)?;
        if lo >= hi {
            return fail(
                format!("arm.q_max_rad[{j}]"),
                format!("a limit above arm.q_min_rad[{j}] = {lo}"),
                hi,
            );
        }
        if hi - lo > 2.0 * std::f64::consts::TAU {
            return fail(
                format!("arm.q_max_rad[{j}]"),
                "a joint range of at most 4π rad",
                hi - lo,
            );
        }
    }
    for (i, row) in a.dh.iter().enumerate() {
        let k = format!("arm.dh[{i}]");
        angle(&format!("{k}.alpha_rad"), row.alpha_rad)?;
        length(&format!("{k}.a_m"), row.a_m)?;
        length(&format!("{k}.d_m"), row.d_m)?;
        angle(&format!("{k}.theta_offset_rad"), row.theta_offset_rad)?;
    }
    for (i, link) in a.links.iter().enumerate() {
        let k = format!("arm.links[{i}]");
        positive_up_to(
            &format!("{k}.mass_kg"),
            link.mass_kg,
            10.0,
            "kg",
            "a link of an arm a multirotor carries",
        )?;
        each(&format!("{k}.com_m"), &link.com_m, length)?;
        let m = link.inertia_kg_m2;
        for (r, row) in m.iter().enumerate() {
            each(&format!("{k}.inertia_kg_m2[{r}]"), row, finite)?;
        }
        for (r, s) in [(0, 1), (0, 2), (1, 2)] {
            if (m[r][s] - m[s][r]).abs() > 1e-12 {
                return fail(
                    format!("{k}.inertia_kg_m2[{r}][{s}]"),
                    format!("a symmetric matrix (equal to [{s}][{r}] = {})", m[s][r]),
                    m[r][s],
                );
            }
        }
        for (d, row) in m.iter().enumerate() {
            positive_up_to(
                &format!("{k}.inertia_kg_m2[{d}][{d}]"),
                row[d],
                10.0,
                "kg·m²",
                "a link of an arm a multirotor carries",
            )?;
        }
    }
    Ok(())
}

fn solver(c: &Config) -> Check {
    let s = &c.solver;
    each("solver.w1", &s.w1, |k, v| {
        within_param(k, v, "AADC_W1", "(weight)")
    })?;
    each("solver.w2", &s.w2, |k, v| {
        positive(k, v, "weight")?;
        within_param(k, v, "AADC_W2", "(weight)")
    })?;
    // The daemon takes each weight as one MAVLink parameter (AADC_W1, AADC_W2).
    one_value("solver.w1", &s.w1)?;
    one_value("solver.w2", &s.w2)?;
    within_param("solver.d_s_m", s.d_s_m, "AADC_D_S", "m")?;
    if s.max_iterations == 0 {
        return fail("solver.max_iterations", "at least 1", 0);
    }
    positive_up_to(
        "solver.step_tolerance_rad",
        s.step_tolerance_rad,
        0.01,
        "rad",
        "a convergence test finer than the servos' 0.0015 rad resolution",
    )?;
    positive_up_to(
        "solver.max_step_rad",
        s.max_step_rad,
        TAU,
        "rad",
        "at most one turn",
    )
}

fn mavlink(c: &Config) -> Check {
    let m = &c.mavlink;
    const SCHEMES: [&str; 6] = [
        "udpin:",
        "udpout:",
        "udpbcast:",
        "tcpin:",
        "tcpout:",
        "serial:",
    ];
    if !SCHEMES.iter().any(|s| m.url.starts_with(s)) {
        return fail(
            "mavlink.url",
            format!("a MAVLink address starting with one of {SCHEMES:?}"),
            format!("{:?}", m.url),
        );
    }
    if m.component_id == 0 {
        return fail("mavlink.component_id", "a component id 1..=255", 0);
    }
    const RATE: &str = "a rate an autopilot's MAVLink streams can reach";
    positive_up_to("mavlink.attitude_hz", m.attitude_hz, 1000.0, "Hz", RATE)?;
    positive_up_to("mavlink.actuator_hz", m.actuator_hz, 1000.0, "Hz", RATE)?;
    positive_up_to("mavlink.telemetry_hz", m.telemetry_hz, 1000.0, "Hz", RATE)?;
    positive_up_to(
        "mavlink.heartbeat_timeout_s",
        m.heartbeat_timeout_s,
        60.0,
        "s",
        "a link loss noticed within a minute",
    )?;
    for (i, entry) in m.allow_from.iter().enumerate() {
        if let Err(e) = crate::routing::AllowRule::parse(entry) {
            return fail(
                format!("mavlink.allow_from[{i}]"),
                "IP:PORT, IP or IP/PREFIX",
                e,
            );
        }
    }
    Ok(())
}

fn servos(c: &Config) -> Check {
    let s = &c.servos;
    if s.path.is_empty() {
        return fail("servos.path", "a serial device path", "\"\"");
    }
    if dynamixel::xm430::code_of_baud(s.baud).is_none() {
        return fail(
            "servos.baud",
            format!(
                "a baud rate the XM430 supports ({})",
                dynamixel::xm430::baud_rates_text()
            ),
            s.baud,
        );
    }
    let mut ids: Vec<u8> = s.joint_ids.to_vec();
    ids.push(s.gripper_id);
    for (i, &id) in ids.iter().enumerate() {
        let key = if i < 4 {
            format!("servos.joint_ids[{i}]")
        } else {
            "servos.gripper_id".to_string()
        };
        if id > 252 {
            return fail(key, "a DYNAMIXEL id 0..=252", id);
        }
        if ids[..i].contains(&id) {
            return fail(key, "an id not used by another servo", id);
        }
    }
    for (j, &sign) in s.signs.iter().enumerate() {
        if sign != 1.0 && sign != -1.0 {
            return fail(format!("servos.signs[{j}]"), "1 or -1", sign);
        }
    }
    each("servos.zero_offsets_rad", &s.zero_offsets_rad, angle)?;
    for j in 0..4 {
        let h = s.home_pose_rad[j];
        let (lo, hi) = (c.arm.q_min_rad[j], c.arm.q_max_rad[j]);
        if !(h.is_finite() && lo <= h && h <= hi) {
            return fail(
                format!("servos.home_pose_rad[{j}]"),
                format!("an angle within arm.q_min_rad..arm.q_max_rad = {lo}..{hi}"),
                h,
            );
        }
    }
    positive_up_to(
        "servos.max_joint_speed_rad_s",
        s.max_joint_speed_rad_s,
        XM430_NO_LOAD_SPEED_RAD_S,
        "rad/s",
        "the XM430-W350's no-load speed, 46 rpm at 12 V",
    )?;
    positive_up_to(
        "servos.max_joint_accel_rad_s2",
        s.max_joint_accel_rad_s2,
        100.0,
        "rad/s²",
        "an acceleration the XM430-W350 can give the arm",
    )?;
    positive_up_to(
        "servos.base_joint_speed_rad_s",
        s.base_joint_speed_rad_s,
        XM430_NO_LOAD_SPEED_RAD_S,
        "rad/s",
        "the XM430-W350's no-load speed, 46 rpm at 12 V",
    )?;
    positive_up_to(
        "servos.base_joint_accel_rad_s2",
        s.base_joint_accel_rad_s2,
        100.0,
        "rad/s²",
        "an acceleration the XM430-W350 can give the arm",
    )?;
    within(
        "servos.max_reaction_torque_nm",
        s.max_reaction_torque_nm,
        (0.0, 10.0),
        "N·m",
        "0 (off) or a torque on the order of the disturbances the swing cancels",
    )?;
    angle("servos.gripper_open_rad", s.gripper_open_rad)?;
    angle("servos.gripper_closed_rad", s.gripper_closed_rad)?;
    for (key, raw, register) in [
        (
            "servos.profile_velocity_raw",
            s.profile_velocity_raw,
            &dynamixel::xm430::PROFILE_VELOCITY,
        ),
        (
            "servos.profile_acceleration_raw",
            s.profile_acceleration_raw,
            &dynamixel::xm430::PROFILE_ACCELERATION,
        ),
        (
            "servos.base_profile_acceleration_raw",
            s.base_profile_acceleration_raw,
            &dynamixel::xm430::PROFILE_ACCELERATION,
        ),
    ] {
        if let Valid::Span(lo, hi) = register.valid
            && !(lo..=hi).contains(&i64::from(raw))
        {
            let why = format!("the range of the servo's {} register", register.name);
            return fail(key, format!("{lo}..={hi} ({why})"), raw);
        }
    }
    if !(1..=1000).contains(&s.read_timeout_ms) {
        return fail(
            "servos.read_timeout_ms",
            "a timeout of 1..=1000 ms (a reply comes within a millisecond)",
            s.read_timeout_ms,
        );
    }
    Ok(())
}

fn daemon(c: &Config) -> Check {
    let d = &c.daemon;
    positive_up_to(
        "daemon.cycle_hz",
        d.cycle_hz,
        1000.0,
        "Hz",
        "a loop the servo bus can follow (about 1 kHz at 1 Mbps)",
    )?;
    positive_up_to(
        "daemon.failsafe_timeout_s",
        d.failsafe_timeout_s,
        10.0,
        "s",
        "the arm goes home within seconds of losing the autopilot",
    )?;
    positive_up_to(
        "daemon.max_swing_yaw_rate_rad_s",
        d.max_swing_yaw_rate_rad_s,
        35.0,
        "rad/s",
        "the fastest rate the daemon takes from the autopilot",
    )?;
    positive_up_to(
        "daemon.stand_down_torque_rate_nm_s",
        d.stand_down_torque_rate_nm_s,
        100.0,
        "N·m/s",
        "a rate of change of the arm's torque",
    )?;
    positive_up_to(
        "daemon.spin_home_yaw_rate_rad_s",
        d.spin_home_yaw_rate_rad_s,
        35.0,
        "rad/s",
        "the fastest rate the daemon takes from the autopilot",
    )?;
    positive_up_to(
        "daemon.authority_window_s",
        d.authority_window_s,
        60.0,
        "s",
        "a window over the disturbances of one flight",
    )?;
    positive_up_to(
        "daemon.authority_rate_per_s",
        d.authority_rate_per_s,
        1000.0,
        "1/s",
        "a rate of change of a fraction",
    )?;
    positive_up_to(
        "daemon.authority_floor_nm",
        d.authority_floor_nm,
        10.0,
        "N·m",
        "a torque on a multirotor",
    )?;
    within(
        "daemon.authority_min",
        d.authority_min,
        (0.0, 1.0),
        "",
        "a fraction of the disturbance",
    )?;
    within(
        "daemon.authority_band_rad_s",
        d.authority_band_rad_s,
        (0.0, 1000.0),
        "rad/s",
        "0 or a bandwidth below the control cycle's",
    )?;
    if d.log_dir.is_empty() {
        return fail("daemon.log_dir", "a directory path", "\"\"");
    }
    Ok(())
}
