//! Range and consistency checks of a parsed configuration.

use super::Config;

/// One failed check: the dotted key, what was expected, what was found.
#[derive(Debug)]
pub(super) struct Violation {
    pub key: String,
    pub expected: String,
    pub got: String,
}

type Check = Result<(), Violation>;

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

fn positive(key: &str, v: f64, unit: &str) -> Check {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        fail(key, format!("a positive number ({unit})"), v)
    }
}

fn non_negative(key: &str, v: f64, unit: &str) -> Check {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        fail(key, format!("a number >= 0 ({unit})"), v)
    }
}

fn each(key: &str, values: &[f64], check: impl Fn(&str, f64) -> Check) -> Check {
    values
        .iter()
        .enumerate()
        .try_for_each(|(i, &v)| check(&format!("{key}[{i}]"), v))
}

/// Runs every check, returning the first violation.
pub(super) fn check(c: &Config) -> Check {
    vehicle(c)?;
    arm(c)?;
    solver(c)?;
    each(
        "observer.bandwidth_rad_s",
        &c.observer.bandwidth_rad_s,
        |k, v| positive(k, v, "rad/s"),
    )?;
    mavlink(c)?;
    servos(c)?;
    daemon(c)
}

fn vehicle(c: &Config) -> Check {
    let v = &c.vehicle;
    positive("vehicle.mass_kg", v.mass_kg, "kg")?;
    each("vehicle.inertia_kg_m2", &v.inertia_kg_m2, |k, x| {
        positive(k, x, "kg·m²")
    })?;
    positive("vehicle.gravity_m_s2", v.gravity_m_s2, "m/s²")?;
    positive("vehicle.rotor_arm_m", v.rotor_arm_m, "m")?;
    positive(
        "vehicle.rotor_thrust_coeff",
        v.rotor_thrust_coeff,
        "N/(rad/s)²",
    )?;
    non_negative("vehicle.rotor_drag_coeff_m", v.rotor_drag_coeff_m, "m")?;
    non_negative("vehicle.motor_lag_s", v.motor_lag_s, "s")?;
    positive(
        "vehicle.motor_speed_max_rad_s",
        v.motor_speed_max_rad_s,
        "rad/s",
    )
}

fn arm(c: &Config) -> Check {
    let a = &c.arm;
    each("arm.mount_m", &a.mount_m, finite)?;
    each("arm.payload_point_m", &a.payload_point_m, finite)?;
    non_negative("arm.payload_kg", a.payload_kg, "kg")?;
    for j in 0..4 {
        let (lo, hi) = (a.q_min_rad[j], a.q_max_rad[j]);
        finite(&format!("arm.q_min_rad[{j}]"), lo)?;
        finite(&format!("arm.q_max_rad[{j}]"), hi)?;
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
        finite(&format!("{k}.alpha_rad"), row.alpha_rad)?;
        finite(&format!("{k}.a_m"), row.a_m)?;
        finite(&format!("{k}.d_m"), row.d_m)?;
        finite(&format!("{k}.theta_offset_rad"), row.theta_offset_rad)?;
    }
    for (i, link) in a.links.iter().enumerate() {
        let k = format!("arm.links[{i}]");
        positive(&format!("{k}.mass_kg"), link.mass_kg, "kg")?;
        each(&format!("{k}.com_m"), &link.com_m, finite)?;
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
            positive(&format!("{k}.inertia_kg_m2[{d}][{d}]"), row[d], "kg·m²")?;
        }
    }
    Ok(())
}

fn solver(c: &Config) -> Check {
    let s = &c.solver;
    each("solver.w1", &s.w1, |k, v| non_negative(k, v, "weight"))?;
    each("solver.w2", &s.w2, |k, v| positive(k, v, "weight"))?;
    finite("solver.d_s_m", s.d_s_m)?;
    if s.max_iterations == 0 {
        return fail("solver.max_iterations", "at least 1", 0);
    }
    positive("solver.step_tolerance_rad", s.step_tolerance_rad, "rad")?;
    positive("solver.max_step_rad", s.max_step_rad, "rad")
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
    positive("mavlink.attitude_hz", m.attitude_hz, "Hz")?;
    positive("mavlink.actuator_hz", m.actuator_hz, "Hz")?;
    positive("mavlink.telemetry_hz", m.telemetry_hz, "Hz")?;
    positive("mavlink.heartbeat_timeout_s", m.heartbeat_timeout_s, "s")?;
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
    if s.baud == 0 {
        return fail("servos.baud", "a baud rate > 0", 0);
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
    each("servos.zero_offsets_rad", &s.zero_offsets_rad, finite)?;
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
    positive(
        "servos.max_joint_speed_rad_s",
        s.max_joint_speed_rad_s,
        "rad/s",
    )?;
    positive(
        "servos.max_joint_accel_rad_s2",
        s.max_joint_accel_rad_s2,
        "rad/s²",
    )?;
    finite("servos.gripper_open_rad", s.gripper_open_rad)?;
    finite("servos.gripper_closed_rad", s.gripper_closed_rad)?;
    if s.read_timeout_ms == 0 {
        return fail("servos.read_timeout_ms", "a timeout >= 1 ms", 0);
    }
    Ok(())
}

fn daemon(c: &Config) -> Check {
    let d = &c.daemon;
    positive("daemon.cycle_hz", d.cycle_hz, "Hz")?;
    positive("daemon.failsafe_timeout_s", d.failsafe_timeout_s, "s")?;
    if d.log_dir.is_empty() {
        return fail("daemon.log_dir", "a directory path", "\"\"");
    }
    Ok(())
}
