//! The `gateway --loopback` binary of an omni robot over Zenoh, as `fleet run` starts it:
//! `cmd` payloads with a lateral velocity (`OmniCmd`) move it sideways, odometry and
//! truth agree; a differential-drive gateway refuses the same payloads and stands still.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;
use common::{free_port, Proc};
use std::process::{Command, Stdio};
use std::time::Duration;

use tubefleet_proto as proto;

const FLEET: &str = "proc-omni";

const OMNI: &str = r#"
robot = 5
fleet = "proc-omni"
[wheels]
kind = "omni3"
radius = 0.03
base_radius = 0.15
encoder_resolution = 4096
max_wheel_speed = 30.0
[limits.lateral]
min_velocity = -0.5
max_velocity = 0.5
[transport]
kind = "serial"
path = "/nonexistent"
"#;

const DIFF: &str = r#"
robot = 5
fleet = "proc-omni"
[wheels]
radius = 0.033
separation = 0.16
encoder_resolution = 4096
[transport]
kind = "serial"
path = "/nonexistent"
"#;

/// Starts `gateway --loopback` on `config`; the process, its port and its log file.
fn gateway(name: &str, config: &str) -> (Proc, u16, std::path::PathBuf) {
    let dir = std::env::temp_dir();
    let id = std::process::id();
    let cfg = dir.join(format!("tubefleet-{name}-{id}.toml"));
    std::fs::write(&cfg, config).expect("write config");
    let log = dir.join(format!("tubefleet-{name}-{id}.log"));
    let port = free_port();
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
    (Proc(child), port, log)
}

/// Plays the agent: waits for odometry, sends (v_x, v_y, ω) = (0, 0.2, 0) for 2 s, then
/// nothing (the gateway's timeout stops the robot); the last odometry and truth.
async fn drive_sideways(port: u16) -> (proto::Odom, proto::Truth) {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").expect("mode");
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .expect("connect");
    c.insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    let s = zenoh::open(c).await.expect("zenoh session");
    let odom = s
        .declare_subscriber(proto::keys::odom(FLEET, 5))
        .with(zenoh::handlers::RingChannel::new(8))
        .await
        .expect("sub");
    let truth = s
        .declare_subscriber(proto::keys::truth(FLEET, 5))
        .with(zenoh::handlers::RingChannel::new(8))
        .await
        .expect("sub");
    let cmd = s
        .declare_publisher(proto::keys::cmd(FLEET, 5))
        .await
        .expect("pub");
    let first = tokio::time::timeout(Duration::from_secs(30), odom.recv_async()).await;
    assert!(matches!(first, Ok(Ok(_))), "no odometry from the gateway");
    for seq in 1..=20u32 {
        let c = proto::OmniCmd {
            cmd: proto::Cmd {
                robot: 5,
                seq,
                stamp_us: 0,
                v: 0.0,
                omega: 0.0,
            },
            vy: 0.2,
        };
        cmd.put(proto::encode(&c)).await.expect("put");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_omni_gateway_process_moves_sideways_on_lateral_commands() {
    let (gw, port, log) = gateway("omni-gw", OMNI);
    let (o, t) = drive_sideways(port).await;
    let err = (o.pose.x - t.pose.x).hypot(o.pose.y - t.pose.y);
    eprintln!(
        "omni process: odom ({:.4}, {:.4}, {:.4}) truth ({:.4}, {:.4}, {:.4}) |Δ| = {:.2} mm",
        o.pose.x,
        o.pose.y,
        o.pose.theta,
        t.pose.x,
        t.pose.y,
        t.pose.theta,
        err * 1e3
    );
    // 2 s of commands plus the 0.5 s until the timeout at 0.2 m/s: about 0.5 m to the left.
    assert!(o.pose.y > 0.4 && o.pose.y < 0.55, "{o:?}");
    assert!(o.pose.x.abs() < 0.01 && o.pose.theta.abs() < 0.01, "{o:?}");
    assert!(err < 0.01, "odometry {err} m from the truth");
    drop(gw);
    let _ = std::fs::remove_file(&log);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_differential_drive_gateway_refuses_lateral_commands() {
    let (gw, port, log) = gateway("diff-gw-vy", DIFF);
    let (o, t) = drive_sideways(port).await;
    eprintln!("diff process: odom {:?}, truth {:?}", o.pose, t.pose);
    assert!(o.pose.x.hypot(o.pose.y) < 1e-3, "moved: {o:?}");
    assert!(t.pose.x.hypot(t.pose.y) < 1e-3, "moved: {t:?}");
    drop(gw);
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(
        text.contains("lateral velocity"),
        "refusal not logged:\n{text}"
    );
    let _ = std::fs::remove_file(&log);
}
