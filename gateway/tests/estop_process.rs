//! The fleet e-stop against a real `gateway` process: the test plays the agent (commands
//! every 100 ms) and the operator (e-stop on `tubefleet/<fleet>/estop`) over Zenoh on
//! 127.0.0.1, and runs the loopback simulator itself on a pseudo-terminal, so it reads the
//! motor controller's setpoint and the true wheel speeds directly.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;
use common::{free_port, Proc};
use std::process::{Command, Stdio};
use std::time::Duration;

use tokio::time::Instant;
use tubefleet_gateway::{loopback, Config};
use tubefleet_proto as proto;

const FLEET: &str = "estop-test";
const ROBOT: u32 = 4;
/// The fleet's control period h (DESIGN.md): the e-stop must act within one.
const H: f64 = 0.2;

const CONFIG: &str = r#"
robot = 4
fleet = "estop-test"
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
"#;

async fn session(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").expect("mode");
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .expect("connect");
    c.insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    zenoh::open(c).await.expect("zenoh session")
}

fn estop(seq: u32, action: proto::EstopAction) -> Vec<u8> {
    proto::encode(&proto::Estop {
        fleet: proto::fleet_tag(FLEET),
        seq,
        action,
        stamp_us: tubefleet_gateway::run::unix_us(),
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fleet_estop_zeroes_the_wheels_within_one_period_and_holds_until_a_newer_release() {
    let cfg = Config::from_toml(CONFIG).expect("config");
    let tau = cfg.loopback.wheel_time_constant;
    let sim = loopback::spawn_pty(&cfg).expect("pty");
    let pty = sim.path.clone().expect("pty path");
    let cfg_path =
        std::env::temp_dir().join(format!("tubefleet-estop-{}.toml", std::process::id()));
    std::fs::write(&cfg_path, CONFIG).expect("write config");
    let log = std::env::temp_dir().join(format!("tubefleet-estop-{}.log", std::process::id()));
    let port = free_port();
    let gw = Proc(
        Command::new(env!("CARGO_BIN_EXE_gateway"))
            .arg("--config")
            .arg(&cfg_path)
            .arg("--port")
            .arg(&pty)
            .args([
                "--listen",
                &format!("tcp/127.0.0.1:{port}"),
                "--no-multicast-scouting",
            ])
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("log file"))
            .spawn()
            .expect("gateway starts"),
    );
    let s = session(port).await;
    let odom = s
        .declare_subscriber(proto::keys::odom(FLEET, ROBOT))
        .with(zenoh::handlers::RingChannel::new(8))
        .await
        .expect("sub");
    let first = tokio::time::timeout(Duration::from_secs(30), odom.recv_async()).await;
    assert!(matches!(first, Ok(Ok(_))), "no odometry from the gateway");
    let cmd = s
        .declare_publisher(proto::keys::cmd(FLEET, ROBOT))
        .await
        .expect("pub");
    let stop = s
        .declare_publisher(proto::keys::estop(FLEET))
        .await
        .expect("pub");
    // The agent keeps commanding (0.2, 0.5) every 100 ms throughout.
    let feeder = tokio::spawn(async move {
        for seq in 1.. {
            let c = proto::Cmd {
                robot: ROBOT,
                seq,
                stamp_us: 0,
                v: 0.2,
                omega: 0.5,
            };
            let _ = cmd.put(proto::encode(&c)).await;
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    });
    let snap = || *sim.snapshot.borrow();
    let moving = |s: &loopback::Snapshot| s.setpoint[0] > 0.0 && s.setpoint[1] > 0.0;
    let t = Instant::now();
    while !moving(&snap()) {
        assert!(t.elapsed() < Duration::from_secs(10), "never drove");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let before = snap();
    assert!(before.wheel_speeds.iter().all(|w| *w > 1.0), "{before:?}");

    // Engage.
    let t0 = Instant::now();
    stop.put(estop(100, proto::EstopAction::Engage))
        .await
        .expect("put");
    let (mut t_set, mut t_stop) = (None, None);
    while t_stop.is_none() {
        let s = snap();
        let dt = t0.elapsed().as_secs_f64();
        if t_set.is_none() && s.setpoint == [0.0, 0.0] {
            t_set = Some(dt);
        }
        if s.wheel_speeds == [0.0, 0.0] {
            t_stop = Some(dt);
        }
        assert!(dt < 5.0, "wheels never stopped: {s:?}");
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let (t_set, t_stop) = (t_set.expect("setpoint"), t_stop.expect("stop"));
    eprintln!(
        "e-stop: publish -> zero setpoint at the motor controller {:.1} ms, -> true wheel \
         speed 0 {:.1} ms (wheels were at {:.2}/{:.2} rad/s, time constant {:.0} ms)",
        t_set * 1e3,
        t_stop * 1e3,
        before.wheel_speeds[0],
        before.wheel_speeds[1],
        tau * 1e3
    );
    // Within one control period; the wheel itself then decays with its time constant from
    // at most 100 rad/s to the 1 mrad/s standstill: ln(1e5) < 12 time constants.
    assert!(t_set <= H, "setpoint zero after {t_set} s");
    assert!(t_stop <= H + 12.0 * tau, "wheels stopped after {t_stop} s");

    // Held while commands keep coming, and a stale release (not newer) changes nothing.
    let hold_until = Instant::now() + Duration::from_millis(1500);
    let mut stale_sent = false;
    let mut samples = 0;
    while Instant::now() < hold_until {
        if !stale_sent && hold_until - Instant::now() < Duration::from_millis(1000) {
            stop.put(estop(99, proto::EstopAction::Release))
                .await
                .expect("put");
            stale_sent = true;
        }
        let s = snap();
        assert_eq!(s.setpoint, [0.0, 0.0], "moved while stopped: {s:?}");
        assert_eq!(s.wheel_speeds, [0.0, 0.0], "moved while stopped: {s:?}");
        samples += 1;
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    assert!(samples > 20, "{samples} samples");

    // A newer release, sent with the operator's `estop` tool: the wheels follow the
    // commands again.
    let t1 = Instant::now();
    let status = tokio::process::Command::new(env!("CARGO_BIN_EXE_estop"))
        .args(["--fleet", FLEET, "release", "--seq", "101"])
        .args([
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--no-multicast-scouting",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .await
        .expect("estop runs");
    assert!(status.success(), "{status:?}");
    while !moving(&snap()) {
        assert!(
            t1.elapsed() < Duration::from_secs(5),
            "did not move after the release"
        );
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    eprintln!(
        "e-stop: `estop release` started -> moving again {:.1} ms (the tool waits 500 ms \
         for its peers)",
        t1.elapsed().as_secs_f64() * 1e3
    );
    // A payload on the e-stop key that does not decode stops the robot too (fail safe).
    let t2 = Instant::now();
    stop.put(vec![0xFFu8, 0x07, 0x13]).await.expect("put");
    while snap().setpoint != [0.0, 0.0] {
        assert!(
            t2.elapsed().as_secs_f64() <= H,
            "garbage on the e-stop key did not stop"
        );
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    feeder.abort();
    let _ = s.close().await;
    drop(gw);
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    for want in [
        "fleet e-stop engaged",
        "ignored an e-stop release not newer",
        "fleet e-stop released",
        "undecodable payload on the e-stop key",
    ] {
        assert!(text.contains(want), "no {want:?} in the log:\n{text}");
    }
    let _ = std::fs::remove_file(&cfg_path);
    let _ = std::fs::remove_file(&log);
}
