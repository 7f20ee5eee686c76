use super::*;

#[test]
fn default_is_valid() {
    Config::default().validate("default").unwrap();
}

#[test]
fn commented_toml_round_trips_to_the_default() {
    let text = to_commented_toml(&Config::default());
    let back = Config::from_toml_str(&text, "printed").unwrap();
    assert_eq!(back, Config::default());
}

#[test]
fn every_key_and_section_of_the_printed_file_has_a_comment() {
    let text = to_commented_toml(&Config::default());
    let lines: Vec<&str> = text.lines().collect();
    let mut commented_keys = 0;
    let mut seen = std::collections::HashSet::new();
    for (i, line) in lines.iter().enumerate() {
        let is_header = line.starts_with('[');
        let is_key = line.contains(" = ") && !line.starts_with('#');
        let first = if is_header {
            seen.insert(line.to_string())
        } else {
            true
        };
        // Keys of repeated array tables are explained once, at the first instance.
        let in_repeat = !is_header && {
            let header = lines[..i].iter().rev().find(|l| l.starts_with('['));
            header.is_some_and(|h| lines[..i].iter().filter(|l| *l == h).count() > 1)
        };
        if (is_header && first) || (is_key && !in_repeat) {
            assert!(lines[i - 1].starts_with("# "), "no comment before {line:?}");
            commented_keys += 1;
        }
    }
    assert!(commented_keys > 50, "{commented_keys}");
    // And every documented path is a real key (no stale comments).
    for path in comments::documented_paths() {
        let leaf = path.rsplit('.').next().unwrap();
        assert!(
            text.contains(&format!("{leaf} = ")) || text.contains(&format!("{path}]")),
            "{path}"
        );
    }
}

#[test]
fn defaults_are_the_paper_vehicle() {
    let c = Config::default();
    assert_eq!(c.arm.links.map(|l| l.mass_kg), [0.238, 0.123, 0.118, 0.224]);
    assert_eq!(c.arm.dh[2].a_m, 0.13023);
    assert_eq!(c.arm.dh[1].theta_offset_rad, -1.3855);
    assert!((c.arm.links[0].inertia_kg_m2[0][0] - 2.90202e-4).abs() < 1e-15);
    assert_eq!(c.solver.w1, [3.0; 3]);
    assert_eq!(c.arm.q_max_rad[2], 1.53);
    assert_eq!(c.observer.bandwidth_rad_s, [8.0, 8.0, 2.0]);
    assert_eq!(c.mavlink.url, "udpin:0.0.0.0:14540");
    assert_eq!(c.mavlink.component_id, 191);
    assert_eq!(c.servos.joint_ids, [11, 12, 13, 14]);
    assert_eq!(c.servos.gripper_id, 15);
}

#[test]
fn partial_file_keeps_other_defaults() {
    let c = Config::from_toml_str("[solver]\nd_s_m = 0.02\n", "t.toml").unwrap();
    assert_eq!(c.solver.d_s_m, 0.02);
    assert_eq!(c.solver.w1, [3.0; 3]);
    assert_eq!(c.arm, ArmConfig::default());
}

#[test]
fn unknown_key_is_named_with_line_and_file() {
    let e = Config::from_toml_str("[solver]\nw1 = [1.0, 1.0, 1.0]\nwl = 3\n", "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.toml"), "{e}");
    assert!(e.contains("wl"), "{e}");
    assert!(e.contains("line 3"), "{e}");
}

#[test]
fn wrong_type_says_what_was_expected() {
    let e = Config::from_toml_str("[servos]\nbaud = \"fast\"\n", "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("`servos.baud`") && e.contains("line 2"), "{e}");
    assert!(e.contains("expected u32"), "{e}");
}

#[test]
fn wrong_array_length_is_an_error() {
    let e = Config::from_toml_str("[solver]\nw2 = [1.0, 1.0]\n", "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("w2") && e.contains("4"), "{e}");
    // Longer than the key takes: refused, not cut to its first values.
    for (text, key, expected) in [
        (
            "[observer]\nbandwidth_rad_s = [10.0, 10.0, 2.0, 7.0]\n",
            "observer.bandwidth_rad_s",
            "expected an array of 3 values, got 4 values [10.0, 10.0, 2.0, 7.0]",
        ),
        (
            "[solver]\nw1 = [1.0, 1.0, 1.0, 9.0]\n",
            "solver.w1",
            "expected an array of 3 values, got 4 values [1.0, 1.0, 1.0, 9.0]",
        ),
    ] {
        let e = Config::from_toml_str(text, "long.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("long.toml: key `{key}`: {expected}")),
            "{e}"
        );
    }
}

#[test]
fn invalid_values_name_the_key() {
    let cases = [
        (
            "[arm]\nq_min_rad = [0.0, -2.05, 2.0, -1.8]\n",
            "arm.q_max_rad[2]",
        ),
        ("[solver]\nw2 = [1.0, 0.0, 1.0, 1.0]\n", "solver.w2[1]"),
        ("[solver]\nw1 = [3.0, 3.0, 1.0]\n", "solver.w1[2]"),
        ("[solver]\nw2 = [1.0, 1.0, 2.0, 1.0]\n", "solver.w2[2]"),
        (
            "[[arm.links]]\nmass_kg = -1.0\ncom_m = [0,0,0]\ninertia_kg_m2 = [[1,0,0],[0,1,0],[0,0,1]]\n",
            "",
        ),
        (
            "[servos]\njoint_ids = [11, 12, 12, 14]\n",
            "servos.joint_ids[2]",
        ),
        (
            "[servos]\nsigns = [1.0, 0.5, 1.0, 1.0]\n",
            "servos.signs[1]",
        ),
        (
            "[servos]\nhome_pose_rad = [0.0, -3.0, 1.0, 0.0]\n",
            "servos.home_pose_rad[1]",
        ),
        ("[mavlink]\nurl = \"http://x\"\n", "mavlink.url"),
        ("[vehicle]\nmass_kg = 0.0\n", "vehicle.mass_kg"),
        (
            "[observer]\nbandwidth_rad_s = [8.0, -1.0, 2.0]\n",
            "observer.bandwidth_rad_s[1]",
        ),
    ];
    for (text, key) in cases {
        let e = Config::from_toml_str(text, "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml"), "{e}");
        assert!(e.contains(key), "{text}: {e}");
    }
}

#[test]
fn links_must_be_exactly_four() {
    // A file giving one [[arm.links]] replaces the whole array, so four are required.
    let text = "[[arm.links]]\nmass_kg = 1.0\ncom_m = [0,0,0]\ninertia_kg_m2 = [[1,0,0],[0,1,0],[0,0,1]]\n";
    let e = Config::from_toml_str(text, "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("links"), "{e}");
}

#[test]
fn missing_file_names_the_path() {
    let e = Config::load(Path::new("/nonexistent/aadc.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/aadc.toml"), "{e}");
}

#[test]
fn physically_absurd_values_are_refused_with_the_range_and_why() {
    let cases = [
        (
            "[arm]\npayload_kg = 1e30\n",
            "arm.payload_kg",
            "0..=2 kg",
            "AADC_LOAD_KG",
        ),
        (
            "[vehicle]\nrotor_thrust_coeff = 1e-300\n",
            "vehicle.rotor_thrust_coeff",
            "1e-10..=0.01 N/(rad/s)²",
            "propellers",
        ),
        (
            "[vehicle]\nmotor_speed_max_rad_s = 1e300\n",
            "vehicle.motor_speed_max_rad_s",
            "10..=10000 rad/s",
            "motor",
        ),
        (
            "[vehicle]\nmass_kg = 5e4\n",
            "vehicle.mass_kg",
            "0.1..=200 kg",
            "multirotor",
        ),
        (
            "[observer]\nbandwidth_rad_s = [8.0, 8.0, 1e6]\n",
            "observer.bandwidth_rad_s[2]",
            "0.5..=200 rad/s",
            "AADC_ESO_W_Y",
        ),
        (
            "[servos]\nmax_joint_speed_rad_s = 50.0\n",
            "servos.max_joint_speed_rad_s",
            "<= 4.8",
            "XM430",
        ),
        ("[servos]\nbaud = 1234\n", "servos.baud", "1000000", "XM430"),
        (
            "[servos]\nprofile_acceleration_raw = 99999\n",
            "servos.profile_acceleration_raw",
            "0..=32767",
            "Profile Acceleration",
        ),
        (
            "[arm]\nmount_m = [0.0, 0.0, 300.0]\n",
            "arm.mount_m[2]",
            "-2..=2 m",
            "arm",
        ),
    ];
    for (text, key, range, why) in cases {
        let e = Config::from_toml_str(text, "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("key `{key}`")) && e.contains(range) && e.contains(why),
            "{text}: {e}"
        );
    }
    // The value itself reads compactly, not as 31 digits.
    let e = Config::from_toml_str("[arm]\npayload_kg = 1e30\n", "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(e.ends_with("got 1e30"), "{e}");
}

#[test]
fn the_signing_key_file_is_read_and_checked_where_the_config_is() {
    let dir = std::env::temp_dir().join(format!("aadc-key-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut c = Config::default();
    assert_eq!(c.signing_key().unwrap(), None);
    let good = dir.join("good.key");
    std::fs::write(&good, format!("{}\n", "ab".repeat(32))).unwrap();
    c.mavlink.signing_key_file = good.display().to_string();
    assert_eq!(c.signing_key().unwrap(), Some([0xab; 32]));
    let short = dir.join("short.key");
    std::fs::write(&short, "abcd").unwrap();
    c.mavlink.signing_key_file = short.display().to_string();
    let e = c.signing_key().unwrap_err().to_string();
    assert!(
        e.contains("mavlink.signing_key_file") && e.contains("short.key") && e.contains("got 4"),
        "{e}"
    );
    c.mavlink.signing_key_file = dir.join("missing.key").display().to_string();
    let e = c.signing_key().unwrap_err().to_string();
    assert!(
        e.contains("missing.key") && e.contains("cannot read"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn airframe_layouts_are_read_and_bad_ones_refused_with_the_key() {
    use crate::airframe::Airframe;
    let quad = Config::from_toml_str(
        "[vehicle]\nairframe = \"quad_x\"\nmotor_numbering = \"ardupilot\"\nrotor_arm_m = 0.25\n",
        "quad.toml",
    )
    .unwrap();
    let af = Airframe::from_config(&quad.vehicle).unwrap();
    assert_eq!(af.rotor_count(), 4);
    assert!((af.rotors()[0].x_m - 0.25 * std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
    let custom = "[vehicle]\nairframe = \"custom\"\n";
    let rotor = |x: f64, y: f64, spin: &str| {
        format!("[[vehicle.rotors]]\nx_m = {x}\ny_m = {y}\nspin = \"{spin}\"\n")
    };
    let good = format!(
        "{custom}{}{}{}{}",
        rotor(0.2, 0.3, "ccw"),
        rotor(-0.2, -0.3, "ccw"),
        rotor(0.2, -0.3, "cw"),
        rotor(-0.2, 0.3, "cw")
    );
    let c = Config::from_toml_str(&good, "custom.toml").unwrap();
    assert_eq!(Airframe::from_config(&c.vehicle).unwrap().rotor_count(), 4);
    // The printed configuration reads back to the same vehicle.
    assert_eq!(
        Config::from_toml_str(&to_commented_toml(&c), "again").unwrap(),
        c
    );
    let err = |text: &str| {
        Config::from_toml_str(text, "bad.toml")
            .unwrap_err()
            .to_string()
    };
    let in_line = format!(
        "{custom}{}{}{}{}",
        rotor(0.3, 0.0, "ccw"),
        rotor(-0.3, 0.0, "ccw"),
        rotor(0.1, 0.0, "cw"),
        rotor(-0.1, 0.0, "cw")
    );
    let e = err(&in_line);
    assert!(
        e.contains("`vehicle.rotors`") && e.contains("rank 3") && e.contains("roll"),
        "{e}"
    );
    let e = err(&format!("{custom}{}", rotor(0.3, 0.0, "ccw")));
    assert!(
        e.contains("`vehicle.rotors`") && e.contains("at least four"),
        "{e}"
    );
    let e = err(&format!(
        "[vehicle]\nairframe = \"quad_x\"\n{}",
        rotor(0.3, 0.0, "ccw")
    ));
    assert!(
        e.contains("`vehicle.rotors`") && e.contains("custom"),
        "{e}"
    );
    let e = err("[vehicle]\nairframe = \"tricopter\"\n");
    assert!(
        e.contains("vehicle.airframe") && e.contains("tricopter"),
        "{e}"
    );
    let e = err("[vehicle]\nmotor_numbering = \"betaflight\"\n");
    assert!(e.contains("vehicle.motor_numbering"), "{e}");
    let e = err(&format!(
        "{custom}[[vehicle.rotors]]\nx_m = 0.1\ny_m = 0.1\nspin = \"left\"\n"
    ));
    assert!(e.contains("left"), "{e}");
    let e = err("[vehicle]\nrotor_drag_coeff_m = 0.0\n");
    assert!(
        e.contains("`vehicle.rotor_drag_coeff_m`") && e.contains("yaw"),
        "{e}"
    );
}

#[test]
fn the_servo_read_timeout_is_given_in_seconds() {
    let mut servos = ServoConfig::default();
    assert_eq!(servos.read_timeout_s(), 0.01);
    servos.read_timeout_ms = 250;
    assert_eq!(servos.read_timeout_s(), 0.25);
}
