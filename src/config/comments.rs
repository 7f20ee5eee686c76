//! The configuration as commented TOML: serialised by `toml`, then each section and key gets the
//! line of explanation (meaning and unit) from the table below.

use super::Config;

/// `(path, comment)`: a section path (`arm`, `arm.dh`) or a key path (`arm.mount_m`).
const COMMENTS: &[(&str, &str)] = &[
    (
        "vehicle",
        "The multirotor (paper §4.1; what the paper leaves open as in method.md).",
    ),
    (
        "vehicle.mass_kg",
        "Mass of the vehicle without the arm, kg.",
    ),
    (
        "vehicle.inertia_kg_m2",
        "Principal inertia about body x, y, z (FRD), kg·m².",
    ),
    ("vehicle.gravity_m_s2", "Gravitational acceleration, m/s²."),
    (
        "vehicle.rotor_arm_m",
        "Distance of each rotor from the centre (named layouts), m.",
    ),
    (
        "vehicle.airframe",
        "Rotor layout: quad_x quad_plus hex_x hex_plus octo_x octo_plus y6, or custom (vehicle.rotors).",
    ),
    (
        "vehicle.motor_numbering",
        "Motor order of the named layouts: px4 or ardupilot (they differ for y6 only).",
    ),
    (
        "vehicle.rotors",
        "custom only: [[vehicle.rotors]] x_m, y_m (m, forward and right of the centre), spin = cw|ccw seen from above; motor 1 first.",
    ),
    (
        "vehicle.rotor_thrust_coeff",
        "Rotor thrust k_f·Ω², k_f in N/(rad/s)².",
    ),
    (
        "vehicle.rotor_drag_coeff_m",
        "Rotor drag torque k_m·thrust, k_m in m.",
    ),
    ("vehicle.motor_lag_s", "First-order motor time constant, s."),
    (
        "vehicle.motor_speed_max_rad_s",
        "Motor speed at full thrust (the end of the thrust curve), rad/s.",
    ),
    (
        "vehicle.output_channels",
        "Motor i is on the autopilot's output channel output_channels[i-1] (1-16; PX4 PWM_MAIN_FUNCn, ArduPilot SERVOn_FUNCTION); empty: motor i on output i.",
    ),
    (
        "vehicle.thrust_model",
        "How a motor output's pulse becomes thrust: speed_linear (rotor speed linear in the pulse, the paper vehicle) | px4 (THR_MDL_FAC) | ardupilot (MOT_SPIN_MIN/MAX, MOT_THST_EXPO).",
    ),
    (
        "vehicle.pwm_min_us",
        "Pulse of zero output, µs: one for all motors, or a list with motor i's at [i-1] (PX4 PWM_MAIN_MINn of its output; ArduPilot MOT_PWM_MIN, one for all).",
    ),
    (
        "vehicle.pwm_max_us",
        "Pulse of full output, µs: one for all motors, or a list with motor i's at [i-1] (PX4 PWM_MAIN_MAXn of its output; ArduPilot MOT_PWM_MAX, one for all).",
    ),
    (
        "vehicle.thr_mdl_fac",
        "thrust_model = px4: PX4's THR_MDL_FAC, thrust = f·s² + (1 − f)·s (0..1).",
    ),
    (
        "vehicle.spin_min",
        "thrust_model = ardupilot: MOT_SPIN_MIN, where thrust starts (0..0.3 of the pulse range).",
    ),
    (
        "vehicle.spin_max",
        "thrust_model = ardupilot: MOT_SPIN_MAX, where thrust saturates (0.9..1).",
    ),
    (
        "vehicle.thrust_expo",
        "thrust_model = ardupilot: MOT_THST_EXPO, the curve's shape (-1..1; 0 linear).",
    ),
    (
        "arm",
        "The arm (OpenMANIPULATOR-X, paper Tables 1 and 2). Frames: modified DH after Craig.",
    ),
    (
        "arm.mount_m",
        "Origin of the arm's base frame in the body frame (same orientation as the body), m.",
    ),
    ("arm.q_min_rad", "Lower joint limits q1..q4, rad."),
    ("arm.q_max_rad", "Upper joint limits q1..q4, rad."),
    (
        "arm.payload_kg",
        "Payload held at start (the paper's ball), kg; AADC_LOAD_KG starts here.",
    ),
    (
        "arm.payload_point_m",
        "Where the payload sits, in link 4's frame, m (default: link 4's centre of mass).",
    ),
    (
        "arm.dh",
        "Modified-DH rows i = 1..4: T = RotX(alpha) TransX(a) RotZ(q_i + theta_offset) TransZ(d).",
    ),
    ("arm.dh.alpha_rad", "Twist alpha_{i-1}, rad."),
    ("arm.dh.a_m", "Length a_{i-1}, m."),
    ("arm.dh.d_m", "Offset d_i, m."),
    (
        "arm.dh.theta_offset_rad",
        "Joint angle offset: theta_i = q_i + theta_offset, rad.",
    ),
    (
        "arm.links",
        "Links 1..4: mass properties in each link's own DH frame.",
    ),
    ("arm.links.mass_kg", "Link mass, kg."),
    ("arm.links.com_m", "Centre of mass in the link frame, m."),
    (
        "arm.links.inertia_kg_m2",
        "Inertia about the centre of mass, link-frame axes, kg·m² (the SITL plant uses it).",
    ),
    (
        "solver",
        "The swing NLP (method.md eqs 12, 14, 15) and the SQP's limits.",
    ),
    (
        "solver.w1",
        "Diagonal of W1, the weight on the torque error, 1/(N·m)²: one value for every axis (the parameter AADC_W1 sets them all).",
    ),
    (
        "solver.w2",
        "Diagonal of W2, the weight on the step from the present pose, 1/rad²: one value for every joint (AADC_W2).",
    ),
    (
        "solver.d_s_m",
        "Every link's centre of mass stays at least this far below the propeller plane (body z >= d_s), m.",
    ),
    (
        "solver.max_iterations",
        "SQP iteration cap per solve; the best feasible pose so far is returned when hit.",
    ),
    (
        "solver.max_time_us",
        "Wall-clock budget per solve, µs (0: none); the best feasible pose so far is returned when hit.",
    ),
    (
        "solver.step_tolerance_rad",
        "Converged when the SQP step is shorter than this (max norm), rad.",
    ),
    (
        "solver.max_step_rad",
        "Trust region: no joint moves more than this in one SQP iteration, rad.",
    ),
    ("observer", "The extended state observer (method.md eq 16)."),
    (
        "observer.bandwidth_rad_s",
        "ESO bandwidth per axis roll, pitch, yaw, rad/s.",
    ),
    (
        "observer.arm_motion",
        "true: the observer works on the whole vehicle's angular momentum, the body's inertia plus the arm's with its joints locked, plus the arm's own momentum from the servos' Present Velocity, so the arm's reaction torque is known, not a lumped disturbance; false: method.md's model (the body's inertia, the arm's motion left out).",
    ),
    (
        "mavlink",
        "The autopilot link (MAVLink 2, common + ardupilotmega).",
    ),
    (
        "mavlink.url",
        "Connection: udpin:HOST:PORT, udpout:HOST:PORT, tcpin:, tcpout:, serial:DEV:BAUD.",
    ),
    (
        "mavlink.system_id",
        "Our system id, and the autopilot we follow; 0 = the first autopilot heard (its heartbeat's id), any other on the link ignored.",
    ),
    (
        "mavlink.component_id",
        "Our component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER).",
    ),
    (
        "mavlink.attitude_hz",
        "Requested rate of ATTITUDE (body rates), Hz.",
    ),
    (
        "mavlink.actuator_hz",
        "Requested rate of the torque source's message, Hz.",
    ),
    (
        "mavlink.torque_source",
        "Propeller torque from: actuator_output_status (PX4, µs) | servo_output_raw (µs) | esc_status (PX4, rpm) | esc_telemetry (ArduPilot ESC_TELEMETRY_1_TO_4..., rpm).",
    ),
    (
        "mavlink.rate_source",
        "Body rates (the observer's samples) from: attitude_quaternion | highres_imu (the raw gyro, at attitude_hz; the attitude still comes from ATTITUDE_QUATERNION).",
    ),
    (
        "mavlink.telemetry_hz",
        "Rate of our DEBUG_VECT / NAMED_VALUE_FLOAT telemetry, Hz.",
    ),
    (
        "mavlink.heartbeat_timeout_s",
        "The autopilot counts as lost after this long without a heartbeat, s.",
    ),
    (
        "mavlink.signing_key_file",
        "File with the 32-byte MAVLink 2 signing key; empty = no signing.",
    ),
    (
        "mavlink.allow_from",
        "UDP links: read MAVLink only from these senders (\"IP:PORT\", \"IP\" or \"IP/PREFIX\", e.g. [\"127.0.0.1:14550\", \"192.168.1.0/24\"]); empty = anyone.",
    ),
    (
        "servos",
        "The DYNAMIXEL bus (XM430-W350, protocol 2.0; raw 2048 = 0 rad).",
    ),
    ("servos.path", "Serial device of the bus (U2D2 or OpenCR)."),
    ("servos.baud", "Bus baud rate, bit/s."),
    ("servos.joint_ids", "Servo ids of joints 1..4."),
    ("servos.gripper_id", "Servo id of the gripper."),
    (
        "servos.signs",
        "Per joint: +1 or -1, joint angle = sign·servo angle + offset.",
    ),
    (
        "servos.zero_offsets_rad",
        "Per joint: joint angle when the servo reads 0 rad (raw 2048), rad.",
    ),
    (
        "servos.profile_velocity_raw",
        "Profile Velocity written at setup, 0.229 rev/min per unit (200 = the XM430-W350's no-load speed; 0 = no limit).",
    ),
    (
        "servos.profile_acceleration_raw",
        "Profile Acceleration written at setup, 214.577 rev/min² per unit (13 ≈ 4.9 rad/s², the swing's own limit). A servo re-plans to stop at every streamed goal: at high values (107 ≈ 40 rad/s²) it stops and starts each cycle, kicking the vehicle; 0 = a step, worse still.",
    ),
    (
        "servos.home_pose_rad",
        "Pose the arm goes to when enabled and when idle, rad.",
    ),
    (
        "servos.max_joint_speed_rad_s",
        "Commanded joint speed limit applied by the daemon, rad/s.",
    ),
    (
        "servos.max_joint_accel_rad_s2",
        "Commanded joint acceleration limit while swinging, rad/s² (the arm's reaction torque on the body grows with it and the observer's hover model leaves it out).",
    ),
    (
        "servos.base_joint_speed_rad_s",
        "Commanded speed limit of joint 1 (the base, about the body's z axis) while swinging, rad/s.",
    ),
    (
        "servos.base_joint_accel_rad_s2",
        "Commanded acceleration limit of joint 1 while swinging, rad/s². Turning the base turns the arm about the yaw axis: its reaction torque is on yaw, not on the tilt the other joints' reaction makes, so the base may be faster, and most torque directions start with a turn of the base.",
    ),
    (
        "servos.base_profile_acceleration_raw",
        "Profile Acceleration of joint 1's servo (as servos.profile_acceleration_raw, which the other joints take), 214.577 rev/min² per unit (21 ≈ 7.9 rad/s², the base's own limit).",
    ),
    (
        "servos.max_reaction_torque_nm",
        "Each joint's acceleration is further limited so that its reaction torque on the body's roll and pitch stays under this, N·m (the arm's model momentum per unit joint rate at the present pose times the acceleration): a folded arm turns fast, an extended one gently. 0: off, the fixed limits alone.",
    ),
    (
        "servos.gripper_open_rad",
        "Gripper servo angle for release, rad.",
    ),
    (
        "servos.gripper_closed_rad",
        "Gripper servo angle for grab, rad.",
    ),
    (
        "servos.read_timeout_ms",
        "Status packet timeout on the bus, ms.",
    ),
    ("daemon", "The daemon's loop and safety."),
    (
        "daemon.enable_at_start",
        "AADC_ENABLE at start: false = the arm only swings once someone enables it.",
    ),
    (
        "daemon.cycle_hz",
        "Control cycle rate (observer, solver, servo command), Hz.",
    ),
    (
        "daemon.failsafe_timeout_s",
        "Inputs older than this put the daemon in failsafe (arm holds), s.",
    ),
    (
        "daemon.max_swing_yaw_rate_rad_s",
        "Above this yaw rate the swing stands down (the arm holds its pose) until the turn slows below half of it, rad/s (the hover torque model leaves out a turning arm's centrifugal and gyroscopic loads).",
    ),
    (
        "daemon.spin_home_yaw_rate_rad_s",
        "Standing down, above this yaw rate the arm goes home at the return speed until the spin is over, rad/s (a displaced arm's centrifugal load grows with the square of the rate).",
    ),
    (
        "daemon.stand_down_torque_rate_nm_s",
        "How fast the arm's roll/pitch torque may change going home while armed and resuming the swing after a spin, N·m/s (an autopilot's rate integrator holds the arm's static torque and re-learns a faster change over seconds).",
    ),
    (
        "daemon.authority_window_s",
        "The swing cancels a·(the observer's disturbance), per roll/pitch axis, with a the correlation of the arm's torque with that disturbance over an exponential window of this time constant, s (a torque the arm lags by more than 60° is better cancelled in part: the best scale is the cosine of the lag).",
    ),
    (
        "daemon.authority_rate_per_s",
        "How fast the swing's authority a may change, 1/s.",
    ),
    (
        "daemon.authority_floor_nm",
        "A windowed RMS disturbance below this (per axis) is not judged, and the authority stays, N·m.",
    ),
    (
        "daemon.authority_min",
        "The least authority, 0..=1 (1: the swing always cancels the whole disturbance estimate).",
    ),
    (
        "daemon.authority_band_rad_s",
        "The authority is judged on both torques through two first-order lags at this bandwidth, rad/s: the band that moves the vehicle's position (0: every frequency alike).",
    ),
    (
        "daemon.keep_arm_tilt_torque",
        "The swing leaves the arm's roll/pitch gravity torque that comes from the body's tilt (the part a held arm makes, a pendulum's) and cancels the disturbance and the arm's torque as if level (false: it cancels the arm's whole torque).",
    ),
    (
        "daemon.swing_only_in_air",
        "The swing waits while the autopilot reports its vehicle on the ground, taking off or landing (EXTENDED_SYS_STATE's landed state; the arm goes home, as when disabled) and swings once it reports it in the air; an autopilot that does not report it (or reports UNDEFINED) is taken at its armed flag alone, and one whose report stops coming is held to its last (false: armed is enough).",
    ),
    ("daemon.log_dir", "Directory for flight logs."),
    (
        "daemon.tlog",
        "Record every MAVLink frame received and sent as a .tlog beside the flight log (aadc-<unix s>.tlog; pymavlink, MAVExplorer and aadc replay read it).",
    ),
];

fn comment_for(path: &str) -> Option<&'static str> {
    COMMENTS.iter().find(|(p, _)| *p == path).map(|(_, c)| *c)
}

/// The section path of a header line: `[arm]` → `arm`, `[[arm.dh]]` → `arm.dh`.
fn header_path(line: &str) -> Option<&str> {
    let t = line.trim();
    let inner = t
        .strip_prefix("[[")
        .and_then(|s| s.strip_suffix("]]"))
        .or_else(|| t.strip_prefix('[').and_then(|s| s.strip_suffix(']')))?;
    Some(inner.trim())
}

/// The configuration as TOML with a comment line before every section and key.
pub fn to_commented_toml(config: &Config) -> String {
    let plain = toml::to_string(config).expect("the configuration types always serialise");
    let mut out = String::from(
        "# aadc configuration. Every key is optional: a missing key takes the default shown here.\n\
         # Units are SI (m, kg, s, rad) unless the key's name says otherwise.\n",
    );
    let mut section = String::new();
    let mut seen_sections: Vec<String> = Vec::new();
    // Keys of a repeated array table (`[[arm.dh]]`) are explained at its first instance only.
    let mut first_instance = true;
    for line in plain.lines() {
        if let Some(path) = header_path(line) {
            section = path.to_string();
            first_instance = !seen_sections.contains(&section);
            if first_instance {
                if let Some(c) = comment_for(&section) {
                    out.push_str(&format!("\n# {c}\n"));
                }
                seen_sections.push(section.clone());
            } else {
                out.push('\n');
            }
        } else if let Some((key, _)) = line.split_once(" = ") {
            if !first_instance {
                out.push_str(line);
                out.push('\n');
                continue;
            }
            let path = format!("{section}.{}", key.trim());
            if let Some(c) = comment_for(&path) {
                out.push_str(&format!("# {c}\n"));
            }
        } else if line.trim().is_empty() {
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

#[cfg(test)]
pub(super) fn documented_paths() -> impl Iterator<Item = &'static str> {
    COMMENTS.iter().map(|(p, _)| *p)
}
