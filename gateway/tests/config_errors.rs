//! Bad configuration is an error that names the key.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

use tubefleet_gateway::Config;

const GOOD: &str = r#"
robot = 3
[wheels]
radius = 0.05
separation = 0.3
encoder_resolution = 1024
[transport]
kind = "serial"
path = "/dev/ttyUSB0"
"#;

fn err(text: &str) -> String {
    match Config::from_toml(text) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn the_good_file_loads_with_documented_defaults() {
    let c = Config::from_toml(GOOD).expect("valid");
    assert_eq!(c.robot, 3);
    assert_eq!(c.fleet, "default");
    assert_eq!(c.timing.command_timeout, 0.5);
    assert_eq!(c.timing.control_period, 0.02);
    let tubefleet_gateway::config::Wheels::Diff(w) = c.wheels else {
        panic!("diff drive is the default: {:?}", c.wheels)
    };
    assert_eq!(w.left_radius_multiplier, 1.0);
    assert_eq!(c.linear.max_velocity, None);
}

#[test]
fn the_shipped_configs_load() {
    for f in [
        "config/loopback.toml",
        "config/can-odrive.toml",
        "config/omni3.toml",
        "config/omni3-odrive.toml",
    ] {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(f);
        if let Err(e) = Config::load(&p) {
            panic!("{f}: {e}");
        }
    }
}

#[test]
fn errors_name_the_key() {
    let cases = [
        (GOOD.replace("radius = 0.05", "radius = -0.05"), "wheels.radius"),
        (GOOD.replace("encoder_resolution = 1024", "encoder_resolution = 0"), "wheels.encoder_resolution"),
        (GOOD.replace("kind = \"serial\"", "kind = \"usb\""), "transport.kind"),
        (GOOD.replace("path = \"/dev/ttyUSB0\"", ""), "transport.path"),
        (format!("{GOOD}\n[timing]\ncommand_timeout = 0.0\n"), "timing.command_timeout"),
        (format!("{GOOD}\n[timing]\ncontrol_period = 1.0\n"), "timing.control_period"),
        (format!("{GOOD}\n[limits.linear]\nmax_velocity = 1.0\n"), "limits.linear.min_velocity"),
        (
            format!("{GOOD}\n[limits.angular]\nmin_acceleration = 1.0\nmax_acceleration = 2.0\n"),
            "limits.angular.min_acceleration",
        ),
        (format!("{GOOD}\n[loopback]\ndisturbance = [0.1, -1.0, 0.0]\n"), "loopback.disturbance"),
        (format!("{GOOD}\n[loopback]\ntruth_rate = 0.0\n"), "loopback.truth_rate"),
        (format!("{GOOD}\n[loopback]\nodrive_fault = {{ axis = 2, code = 32, after = 1.0 }}\n"), "loopback.odrive_fault.axis"),
        (format!("{GOOD}\n[loopback]\nodrive_fault = {{ axis = 0, code = 0, after = 1.0 }}\n"), "loopback.odrive_fault.code"),
        (format!("{GOOD}\n[loopback]\nodrive_fault = {{ axis = 0, code = 32, after = -1.0 }}\n"), "loopback.odrive_fault.after"),
        (format!("{GOOD}\n[loopback]\nodrive_fault = {{ axis = 0, code = 32, when = 1.0 }}\n"), "when"),
        (format!("{GOOD}\nwheelz = 1\n"), "wheelz"),
        (GOOD.replace("radius = 0.05", "radius = 0.05\nradious = 1"), "radious"),
        (
            GOOD.replace("kind = \"serial\"\npath = \"/dev/ttyUSB0\"", "kind = \"can\"\ninterface = \"can0\"\nprotocol = \"odrive\"\nleft_node = 1\nright_node = 99"),
            "transport.right_node",
        ),
    ];
    for (text, key) in cases {
        let e = err(&text);
        assert!(e.contains(key), "error for `{key}` does not name it: {e}");
    }
}

const OMNI: &str = r#"
robot = 3
[wheels]
kind = "omni3"
radius = 0.03
base_radius = 0.15
encoder_resolution = 1024
[transport]
kind = "serial"
path = "/dev/ttyUSB0"
"#;

#[test]
fn an_omni3_file_loads_with_documented_defaults() {
    use tubefleet_gateway::config::Wheels;
    let c = Config::from_toml(OMNI).expect("valid");
    let Wheels::Omni3(w) = c.wheels else {
        panic!("{:?}", c.wheels)
    };
    assert_eq!(
        (w.radius, w.base_radius, w.encoder_resolution),
        (0.03, 0.15, 1024)
    );
    let deg = w.angles.map(f64::to_degrees);
    assert!(
        deg.iter()
            .zip([0.0, 120.0, 240.0])
            .all(|(a, b)| (a - b).abs() < 1e-9),
        "{deg:?}"
    );
    assert_eq!(w.directions, [1, 1, 1]);
    assert_eq!(w.max_wheel_speed, None);
    assert_eq!((c.wheels.count(), c.lateral.max_velocity), (3, None));
    // Every existing file is a differential drive without saying so.
    assert!(matches!(
        Config::from_toml(GOOD).expect("valid").wheels,
        Wheels::Diff(_)
    ));
    let c = Config::from_toml(&OMNI.replace(
        "kind = \"serial\"\npath = \"/dev/ttyUSB0\"",
        "kind = \"can\"\ninterface = \"can0\"\nprotocol = \"odrive\"\nnodes = [4, 5, 6]",
    ))
    .expect("valid");
    assert!(matches!(
        c.transport,
        tubefleet_gateway::config::TransportConfig::Can {
            protocol: tubefleet_gateway::config::CanProtocol::Odrive3 { nodes: [4, 5, 6] },
            ..
        }
    ));
}

#[test]
fn omni3_errors_name_the_key() {
    let odrive = |nodes: &str| {
        OMNI.replace(
            "kind = \"serial\"\npath = \"/dev/ttyUSB0\"",
            &format!("kind = \"can\"\ninterface = \"can0\"\nprotocol = \"odrive\"\n{nodes}"),
        )
    };
    let cases = [
        (OMNI.replace("kind = \"omni3\"", "kind = \"omni4\""), "wheels.kind"),
        (OMNI.replace("base_radius = 0.15\n", ""), "wheels.base_radius"),
        (OMNI.replace("base_radius = 0.15", "base_radius = 0.0"), "wheels.base_radius"),
        (OMNI.replace("radius = 0.03", "radius = -0.03"), "wheels.radius"),
        (
            OMNI.replace("base_radius = 0.15", "base_radius = 0.15\nseparation = 0.3"),
            "wheels.separation",
        ),
        (
            OMNI.replace("base_radius = 0.15", "base_radius = 0.15\nleft_radius_multiplier = 1.0"),
            "wheels.left_radius_multiplier",
        ),
        (
            OMNI.replace("base_radius = 0.15", "base_radius = 0.15\nangles_deg = [0.0, 0.0, 240.0]"),
            "wheels.angles_deg",
        ),
        (
            OMNI.replace("base_radius = 0.15", "base_radius = 0.15\nangles_deg = [0.0, 120.0, nan]"),
            "wheels.angles_deg",
        ),
        (
            OMNI.replace("base_radius = 0.15", "base_radius = 0.15\nangles_deg = [0.0, 120.0]"),
            "angles_deg",
        ),
        (
            OMNI.replace("base_radius = 0.15", "base_radius = 0.15\ndirections = [1, 0, -1]"),
            "wheels.directions",
        ),
        (
            OMNI.replace("base_radius = 0.15", "base_radius = 0.15\nmax_wheel_speed = -3.0"),
            "wheels.max_wheel_speed",
        ),
        (
            format!("{OMNI}\n[limits.lateral]\nmax_velocity = 0.5\n"),
            "limits.lateral.min_velocity",
        ),
        (format!("{GOOD}\n[limits.lateral]\nmin_velocity = -0.5\nmax_velocity = 0.5\n"), "limits.lateral"),
        (GOOD.replace("separation = 0.3", "base_radius = 0.15"), "wheels.base_radius"),
        (GOOD.replace("separation = 0.3\n", ""), "wheels.separation"),
        (
            GOOD.replace("separation = 0.3", "separation = 0.3\ndirections = [1, 1, 1]"),
            "wheels.directions",
        ),
        (odrive(""), "transport.nodes"),
        (odrive("nodes = [1, 2]"), "transport.nodes"),
        (odrive("nodes = [1, 2, 1]"), "transport.nodes"),
        (odrive("nodes = [1, 2, 64]"), "transport.nodes"),
        (odrive("nodes = [1, 2, 3]\nleft_node = 1"), "transport.left_node"),
        (odrive("nodes = [1, 2, 3]\nright_direction = -1"), "transport.right_direction"),
        (
            GOOD.replace(
                "kind = \"serial\"\npath = \"/dev/ttyUSB0\"",
                "kind = \"can\"\ninterface = \"can0\"\nprotocol = \"odrive\"\nleft_node = 1\nright_node = 2\nnodes = [1, 2, 3]",
            ),
            "transport.nodes",
        ),
        (
            format!("{OMNI}\n[loopback]\nodrive_fault = {{ axis = 3, code = 32, after = 1.0 }}\n"),
            "loopback.odrive_fault.axis",
        ),
    ];
    for (text, key) in cases {
        let e = err(&text);
        assert!(
            e.contains(key),
            "error for `{key}` does not name it: {e}\n{text}"
        );
    }
    // Wheel 2 is a wheel of an omni robot.
    let ok = format!("{OMNI}\n[loopback]\nodrive_fault = {{ axis = 2, code = 32, after = 1.0 }}\n");
    assert!(Config::from_toml(&ok).is_ok());
}

#[test]
fn a_scenario_sets_the_loopback_disturbance_and_the_start_pose() {
    let mut c = Config::from_toml(GOOD).expect("valid");
    c.robot = 1;
    let p =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/scenarios/paper-sim.toml");
    tubefleet_gateway::cli::apply_scenario(&mut c, &p).expect("scenario");
    assert_eq!(c.loopback.disturbance, [1e-3, 1e-3, 5e-4]);
    assert_eq!(c.loopback.dt, 0.2);
    assert_eq!(c.loopback.start[0], 0.2);
    assert_eq!(c.initial_pose, Some(c.loopback.start));
    c.robot = 99;
    let e = tubefleet_gateway::cli::apply_scenario(&mut c, &p).expect_err("no robot 99");
    assert!(e.to_string().contains("id = 99"), "{e}");
}
