//! Helpers for the gateway tests.
#![allow(dead_code)]

use tubefleet_gateway::Config;
use tubefleet_proto as proto;

/// A test configuration: no acceleration limits unless `extra` adds them.
pub fn config(extra: &str) -> Config {
    let text = format!(
        r#"
robot = 1
[wheels]
radius = 0.033
separation = 0.16
encoder_resolution = 4096
[timing]
command_timeout = 0.5
control_period = 0.02
[transport]
kind = "serial"
path = "/nonexistent"
{extra}
"#
    );
    match Config::from_toml(&text) {
        Ok(c) => c,
        Err(e) => panic!("test config: {e}"),
    }
}

/// The differential-drive geometry of a configuration (panics for another kind).
pub fn diff_wheels(c: &Config) -> tubefleet_gateway::config::DiffWheels {
    match c.wheels {
        tubefleet_gateway::config::Wheels::Diff(w) => w,
        other => panic!("not a differential drive: {other:?}"),
    }
}

/// A three-wheel omni test configuration (r = 30 mm, L = 150 mm, wheels at 0°, 120°,
/// 240°, 4096 counts/rev) on serial, no limits unless `extra` adds them.
pub fn omni_config(extra: &str) -> Config {
    let text = format!(
        r#"
robot = 1
[wheels]
kind = "omni3"
radius = 0.03
base_radius = 0.15
encoder_resolution = 4096
[timing]
command_timeout = 0.5
control_period = 0.02
[transport]
kind = "serial"
path = "/nonexistent"
{extra}
"#
    );
    match Config::from_toml(&text) {
        Ok(c) => c,
        Err(e) => panic!("omni test config: {e}"),
    }
}

/// A command with a lateral velocity.
pub fn omni_cmd(seq: u32, v: f64, vy: f64, omega: f64) -> proto::OmniCmd {
    proto::OmniCmd {
        cmd: cmd(seq, v, omega),
        vy,
    }
}

/// A command.
pub fn cmd(seq: u32, v: f64, omega: f64) -> proto::Cmd {
    proto::Cmd {
        robot: 1,
        seq,
        stamp_us: 0,
        v,
        omega,
    }
}
