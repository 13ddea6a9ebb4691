//! The real binaries as a user runs them: `gateway --loopback`, and `loopback` + `gateway
//! --port`, talking Zenoh over TCP on 127.0.0.1 with multicast scouting off. The test is
//! the agent: it publishes `cmd` and reads `odom` and `truth`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;
use common::{free_port, Proc};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use tubefleet_proto as proto;

const CONFIG: &str = r#"
robot = 4
fleet = "proc-test"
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

fn write_config(name: &str) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("tubefleet-{name}-{}.toml", std::process::id()));
    std::fs::write(&p, CONFIG).expect("write config");
    p
}

async fn agent_session(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").expect("mode");
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .expect("connect");
    c.insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    zenoh::open(c).await.expect("zenoh session")
}

/// Plays the agent: waits for odometry, drives (0.2, 0.5) for 2 s, stops; returns the
/// last odometry and truth.
async fn drive(port: u16, robot: u32) -> (proto::Odom, proto::Truth) {
    let s = agent_session(port).await;
    let fleet = "proc-test";
    // Ring channels keep the newest samples (odometry comes at 100 Hz).
    let odom = s
        .declare_subscriber(proto::keys::odom(fleet, robot))
        .with(zenoh::handlers::RingChannel::new(8))
        .await
        .expect("sub");
    let truth = s
        .declare_subscriber(proto::keys::truth(fleet, robot))
        .with(zenoh::handlers::RingChannel::new(8))
        .await
        .expect("sub");
    let cmd = s
        .declare_publisher(proto::keys::cmd(fleet, robot))
        .await
        .expect("pub");
    let first = tokio::time::timeout(Duration::from_secs(30), odom.recv_async()).await;
    assert!(
        matches!(first, Ok(Ok(_))),
        "no odometry from the gateway process"
    );
    // A malformed payload must not hurt.
    cmd.put(vec![0xFFu8, 0x00, 0x13]).await.expect("put");
    for seq in 1..=20u32 {
        let c = proto::Cmd {
            robot,
            seq,
            stamp_us: 0,
            v: 0.2,
            omega: 0.5,
        };
        cmd.put(proto::encode(&c)).await.expect("put");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // Silence: the gateway's timeout stops the robot.
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let mut last_odom = None;
    while let Ok(Some(sample)) = odom.try_recv() {
        last_odom = proto::decode::<proto::Odom>(&sample.payload().to_bytes()).ok();
    }
    let mut last_truth = None;
    while let Ok(Some(sample)) = truth.try_recv() {
        last_truth = proto::decode::<proto::Truth>(&sample.payload().to_bytes()).ok();
    }
    let _ = s.close().await;
    (last_odom.expect("odom"), last_truth.expect("truth"))
}

fn check(o: &proto::Odom, t: &proto::Truth, robot: u32) {
    let err = ((o.pose.x - t.pose.x).powi(2) + (o.pose.y - t.pose.y).powi(2)).sqrt();
    eprintln!(
        "process: odom ({:.4}, {:.4}, {:.4}) truth ({:.4}, {:.4}, {:.4}) |Δ| = {:.2} mm",
        o.pose.x,
        o.pose.y,
        o.pose.theta,
        t.pose.x,
        t.pose.y,
        t.pose.theta,
        err * 1e3
    );
    assert_eq!(o.robot, robot);
    // 2 s of (0.2, 0.5) plus the 0.5 s until the gateway timeout: about 1.25 rad around a
    // 0.4 m radius circle.
    assert!(o.pose.theta > 1.0 && o.pose.theta < 1.3, "{o:?}");
    assert!(err < 0.01);
    assert!(o.v.abs() < 1e-3, "still moving after the timeout: {o:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gateway_with_loopback_drives_and_times_out() {
    let cfg = write_config("gw-loopback");
    let port = free_port();
    let log = std::env::temp_dir().join(format!("tubefleet-gw-{}.log", std::process::id()));
    let child = Command::new(env!("CARGO_BIN_EXE_gateway"))
        .args(["--config"])
        .arg(&cfg)
        .args([
            "--loopback",
            "--listen",
            &format!("tcp/127.0.0.1:{port}"),
            "--no-multicast-scouting",
        ])
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log file"))
        .spawn()
        .expect("gateway starts");
    let mut gw = Proc(child);
    let (o, t) = drive(port, 4).await;
    check(&o, &t, 4);
    assert!(gw.0.try_wait().expect("wait").is_none(), "gateway exited");
    drop(gw);
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(
        text.contains("commanding zero"),
        "no timeout in the log:\n{text}"
    );
    assert!(
        text.contains("bad cmd payload"),
        "malformed payload not logged:\n{text}"
    );
    let _ = std::fs::remove_file(&cfg);
    let _ = std::fs::remove_file(&log);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn separate_loopback_binary_prints_its_pty_for_the_gateway() {
    let cfg = write_config("sep-loopback");
    let port = free_port();
    let mut sim = Proc(
        Command::new(env!("CARGO_BIN_EXE_loopback"))
            .args(["--config"])
            .arg(&cfg)
            .args([
                "--listen",
                &format!("tcp/127.0.0.1:{port}"),
                "--no-multicast-scouting",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("loopback starts"),
    );
    let mut line = String::new();
    BufReader::new(sim.0.stdout.take().expect("stdout"))
        .read_line(&mut line)
        .expect("pty path");
    let path = line.trim().to_owned();
    assert!(path.starts_with("/dev/pts/"), "{path:?}");
    let _gw = Proc(
        Command::new(env!("CARGO_BIN_EXE_gateway"))
            .args(["--config"])
            .arg(&cfg)
            .args([
                "--port",
                &path,
                "--connect",
                &format!("tcp/127.0.0.1:{port}"),
                "--no-multicast-scouting",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("gateway starts"),
    );
    let (o, t) = drive(port, 4).await;
    check(&o, &t, 4);
    let _ = std::fs::remove_file(&cfg);
}
