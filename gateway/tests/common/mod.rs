//! Helpers for the gateway tests.
#![allow(dead_code)]

use tubefleet_gateway::Config;

/// A child process killed (and reaped) when the test ends, passed or not.
pub struct Proc(pub std::process::Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A TCP port that was free a moment ago.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("port")
}
use tubefleet_proto as proto;

/// A test configuration on serial with these `[wheels]` lines, a 0.5 s command timeout,
/// a 20 ms control period and whatever `extra` adds.
fn config_with(wheels: &str, extra: &str) -> Config {
    let text = format!(
        r#"
robot = 1
[wheels]
{wheels}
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

/// A test configuration: no acceleration limits unless `extra` adds them.
pub fn config(extra: &str) -> Config {
    config_with(
        "radius = 0.033\nseparation = 0.16\nencoder_resolution = 4096",
        extra,
    )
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
    config_with(
        "kind = \"omni3\"\nradius = 0.03\nbase_radius = 0.15\nencoder_resolution = 4096",
        extra,
    )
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
