//! A motor fault through the real `gateway --loopback` process: the loopback ODrive pair
//! raises a latched DRV_FAULT on its own (`[loopback] odrive_fault`), and the test, playing
//! the agent over Zenoh, sees the `MotorFault` on the robot's `fault` key and the robot
//! stopped in its odometry while it keeps commanding.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;
use common::{free_port, Proc};
use std::process::{Command, Stdio};
use std::time::Duration;

use tubefleet_proto as proto;

const FLEET: &str = "fault-test";
const ROBOT: u32 = 4;

const CONFIG: &str = r#"
robot = 4
fleet = "fault-test"
[wheels]
radius = 0.033
separation = 0.16
encoder_resolution = 4096
[timing]
command_timeout = 0.5
control_period = 0.02
[transport]
kind = "can"
interface = "can0"
protocol = "odrive"
left_node = 0
right_node = 1
[loopback]
firmware_timeout = 0.25
odrive_fault = { axis = 1, code = 0x20, after = 2.0 }
"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_latched_odrive_fault_is_published_and_the_robot_stays_stopped() {
    let cfg = std::env::temp_dir().join(format!("tubefleet-fault-{}.toml", std::process::id()));
    std::fs::write(&cfg, CONFIG).expect("write config");
    let log = std::env::temp_dir().join(format!("tubefleet-fault-{}.log", std::process::id()));
    let port = free_port();
    let _gw = Proc(
        Command::new(env!("CARGO_BIN_EXE_gateway"))
            .arg("--config")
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
            .expect("gateway starts"),
    );
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").expect("mode");
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .expect("connect");
    c.insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    let s = zenoh::open(c).await.expect("zenoh session");
    let faults = s
        .declare_subscriber(proto::keys::fault(FLEET, ROBOT))
        .await
        .expect("sub");
    let odom = s
        .declare_subscriber(proto::keys::odom(FLEET, ROBOT))
        .with(zenoh::handlers::RingChannel::new(4))
        .await
        .expect("sub");
    let cmd = s
        .declare_publisher(proto::keys::cmd(FLEET, ROBOT))
        .await
        .expect("pub");
    let feeder = tokio::spawn(async move {
        for seq in 1.. {
            let c = proto::Cmd {
                robot: ROBOT,
                seq,
                stamp_us: 0,
                v: 0.2,
                omega: 0.0,
            };
            let _ = cmd.put(proto::encode(&c)).await;
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    });
    let sample = tokio::time::timeout(Duration::from_secs(30), faults.recv_async())
        .await
        .expect("a motor fault within 30 s")
        .expect("sample");
    let f: proto::MotorFault = proto::decode(&sample.payload().to_bytes()).expect("decodes");
    assert_eq!(
        (f.fleet, f.robot, f.axis, f.code, f.class, f.active),
        (
            proto::fleet_tag(FLEET),
            ROBOT,
            1,
            0x20,
            proto::FaultClass::Latched,
            true
        )
    );
    let latest = || {
        let mut last = None;
        while let Ok(Some(x)) = odom.try_recv() {
            last = proto::decode::<proto::Odom>(&x.payload().to_bytes()).ok();
        }
        last
    };
    // The robot had driven before the fault, and stops: the pose no longer changes over
    // a second of commands (the wheels' decay takes well under 0.5 s).
    tokio::time::sleep(Duration::from_millis(500)).await;
    let a = latest().expect("odometry");
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let b = latest().expect("odometry");
    feeder.abort();
    eprintln!("fault: odom after the fault {a:?} -> {b:?}");
    assert!(a.pose.x > 0.05, "never drove: {a:?}");
    assert_eq!(
        (a.pose.x, a.pose.y),
        (b.pose.x, b.pose.y),
        "moved after a latched fault"
    );
    assert_eq!((b.v, b.omega), (0.0, 0.0));
    let _ = s.close().await;
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(text.contains("motor fault 0x00000020"), "{text}");
    let _ = std::fs::remove_file(&cfg);
    let _ = std::fs::remove_file(&log);
}
