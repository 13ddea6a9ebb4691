//! ROS 2 end to end: a lossless `fleet run` of `paper-sim` (real agents, gateways and
//! loopback simulators over Zenoh) with `tf-ros2-bridge` connected to its router, seen
//! by a Zenoh router in this test that stands for the ROS 2 side (rmw_zenohd and a node,
//! as README.md "From a ROS 2 machine"; the bridge connects to it and to the fleet): it
//! subscribes to robot 1's `cmd_vel`, `odom` and `plan` on rmw_zenoh's key expressions,
//! decodes the CDR (with the bridge crate's decoder; its encoder is checked against
//! rosbags in `ros2/tests/cdr_golden.rs`) and the rmw attachment, and publishes a CDR
//! `geometry_msgs/PoseStamped` on robot 1's `goal_pose`. The robot must then drive to
//! that goal: its recorded true pose ends within the goal tolerance of it, far from its
//! scenario goal. No timing assertion: the goal is re-sent every 0.5 s until a plan on
//! `plan` heads for it, and the run (20 s of scenario time) ends when every robot has
//! arrived.

use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use serde_json::Value;
use tubefleet_ros2::cdr::{self, Header, Odometry, Path as RosPath, Point, Pose, PoseStamped};
use tubefleet_ros2::cdr::{Time, Twist};
use tubefleet_ros2::convert::quaternion_from_yaw;
use tubefleet_ros2::rmw::{self, Attachment, TypeInfo};
use tubefleet_tests::{
    bin_dir, free_port, one_fleet_at_a_time, read_json, scenario_variant, scratch, spawn_logged,
    wait_child as wait,
};
use zenoh::handlers::{RingChannel, RingChannelHandler};
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

const ROBOT: u64 = 1;
/// Robot 1's new goal: south-east of its start (0.2, 0.2), away from the others' paths
/// and goals, 1.9 m from its scenario goal (1.8, 1.8).
const GOAL: [f64; 3] = [1.0, 0.1, 0.0];

/// `tf-ros2-bridge`, built here when `cargo test -p tubefleet-tests` has not built it.
fn bridge_bin() -> std::path::PathBuf {
    let b = bin_dir().join("tf-ros2-bridge");
    if !b.exists() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut c = Command::new(cargo);
        let st = tubefleet_tests::bins::clean_cargo_env(&mut c)
            .current_dir(tubefleet_tests::workspace())
            .args(["build", "-p", "tubefleet-ros2", "--bin", "tf-ros2-bridge"])
            .status()
            .expect("cargo build tf-ros2-bridge");
        assert!(st.success() && b.exists(), "cannot build {}", b.display());
    }
    b
}

/// Kills the child when the test ends, passed or not.
struct Reap(Child);

impl Drop for Reap {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn wait_listening(port: u16) {
    let t = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "fleet run never listened"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The ROS 2 side's router (rmw_zenohd's part, README "From a ROS 2 machine"), on
/// `port`; the bridge connects to it and to the fleet's router.
async fn ros_router(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"router\"").expect("mode");
    c.insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .expect("listen");
    zenoh::open(c).await.expect("zenoh session")
}

fn topic(what: &str) -> String {
    format!("/paper_sim/robot{ROBOT}/{what}")
}

/// A subscriber to robot 1's topic `what` that keeps the newest samples only. (A FIFO
/// handler blocks zenoh's receive path for the whole link once full: an unread `odom` at
/// 100 Hz would stop `plan` from arriving after 2.5 s.)
async fn ros_sub(
    s: &zenoh::Session,
    what: &str,
    ty: &TypeInfo,
) -> Subscriber<RingChannelHandler<Sample>> {
    s.declare_subscriber(rmw::topic_key(0, &topic(what), ty))
        .with(RingChannel::new(16))
        .await
        .expect("subscribe")
}

/// The next sample on `sub` (at most 60 s), its payload and its rmw attachment.
async fn next(sub: &Subscriber<RingChannelHandler<Sample>>, what: &str) -> (Vec<u8>, Attachment) {
    let s = tokio::time::timeout(Duration::from_secs(60), sub.recv_async())
        .await
        .unwrap_or_else(|_| panic!("nothing on {what}"))
        .expect("sample");
    let att = s
        .attachment()
        .map(|a| a.to_bytes().into_owned())
        .unwrap_or_default();
    let att = Attachment::decode(&att).unwrap_or_else(|e| panic!("{what}: {e}"));
    (s.payload().to_bytes().into_owned(), att)
}

fn goal_pose() -> Vec<u8> {
    cdr::encode(&PoseStamped {
        header: Header {
            stamp: Time::default(),
            frame_id: "map".into(),
        },
        pose: Pose {
            position: Point {
                x: GOAL[0],
                y: GOAL[1],
                z: 0.0,
            },
            orientation: quaternion_from_yaw(GOAL[2]),
        },
    })
}

/// Whether a ROS 2 `Path` ends nearer the new goal than robot 1's scenario goal.
fn heads_for_goal(path: &RosPath) -> bool {
    path.poses.last().is_some_and(|q| {
        let e = &q.pose.position;
        (e.x - GOAL[0]).hypot(e.y - GOAL[1]) < (e.x - 1.8).hypot(e.y - 1.8)
    })
}

/// While the fleet drives: robot 1's ROS 2 topics arrive and decode, and the goal is
/// sent (every 0.5 s) until a plan on `plan` heads for it.
async fn talk_ros2(s: &zenoh::Session) {
    let cmd = ros_sub(s, "cmd_vel", &rmw::TWIST).await;
    let odom = ros_sub(s, "odom", &rmw::ODOMETRY).await;
    let plan = ros_sub(s, "plan", &rmw::PATH).await;
    let goal_key = rmw::topic_key(0, &topic("goal_pose"), &rmw::POSE_STAMPED);
    let gid = rmw::gid("tubefleet test goal publisher");

    let mut seq = 0i64;
    let mut plans = 0;
    let t = Instant::now();
    'sending: loop {
        seq += 1;
        let att = Attachment {
            sequence_number: seq,
            source_timestamp: tubefleet_ros2::bridge::now_ns(),
            gid,
        };
        s.put(&goal_key, goal_pose())
            .attachment(att.encode().to_vec())
            .await
            .expect("put goal_pose");
        let until = Instant::now() + Duration::from_millis(500);
        while let Ok(Ok(smp)) = tokio::time::timeout_at(until.into(), plan.recv_async()).await {
            let att = smp.attachment().map(|a| a.to_bytes().into_owned());
            Attachment::decode(&att.unwrap_or_default()).expect("plan: rmw attachment");
            let path: RosPath = cdr::decode(&smp.payload().to_bytes()).expect("CDR Path");
            plans += 1;
            // N + 1 finite poses in `map`.
            assert_eq!(path.header.frame_id, "map");
            assert_eq!(path.poses.len(), 31, "N + 1 poses");
            assert!(path.poses.iter().all(|q| {
                let p = &q.pose.position;
                p.x.is_finite() && p.y.is_finite() && q.header.frame_id == "map"
            }));
            if heads_for_goal(&path) {
                break 'sending;
            }
        }
        assert!(
            t.elapsed() < Duration::from_secs(90),
            "no plan of robot {ROBOT} heads for the ROS 2 goal ({seq} goal_pose samples \
             sent, {plans} plans received)"
        );
    }
    eprintln!(
        "robot {ROBOT} heads for the ROS 2 goal after {seq} goal_pose samples, {plans} plans"
    );

    graph_has_robot_1(s).await;

    // cmd_vel: a Twist in the plane, within the scenario's bounds.
    let (b, a) = next(&cmd, "cmd_vel").await;
    let tw: Twist = cdr::decode(&b).expect("cmd_vel is a CDR Twist");
    assert!(a.sequence_number >= 1);
    assert!((0.0..=0.5 + 1e-9).contains(&tw.linear.x), "{tw:?}");
    assert!(tw.linear.y == 0.0 && tw.angular.x == 0.0 && tw.angular.y == 0.0);
    // odom: frames robot1/odom → robot1/base_link, finite pose.
    let (b, _) = next(&odom, "odom").await;
    let od: Odometry = cdr::decode(&b).expect("odom is a CDR Odometry");
    assert_eq!(od.header.frame_id, format!("robot{ROBOT}/odom"));
    assert_eq!(od.child_frame_id, format!("robot{ROBOT}/base_link"));
    let p = &od.pose.pose.position;
    assert!(p.x.is_finite() && p.y.is_finite(), "{p:?}");
}

/// The ROS 2 graph as rmw_zenoh's graph cache builds it: a liveliness query on
/// `@ros2_lv/0/**` answers with robot 1's node and its endpoints, in the format of
/// rmw_zenoh's design document (`@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/
/// <enclave>/<namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`, `/` mangled to `%`),
/// parsed here field by field rather than rebuilt with the bridge's own functions.
async fn graph_has_robot_1(s: &zenoh::Session) {
    let replies = s
        .liveliness()
        .get("@ros2_lv/0/**")
        .timeout(Duration::from_secs(5))
        .await
        .expect("liveliness get");
    let mut tokens = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(smp) = r.result() {
            tokens.push(smp.key_expr().as_str().to_owned());
        }
    }
    let fields: Vec<Vec<&str>> = tokens.iter().map(|t| t.split('/').collect()).collect();
    let ns = format!("%paper_sim%robot{ROBOT}");
    let ours: Vec<&Vec<&str>> = fields
        .iter()
        .filter(|f| f.len() >= 9 && f[1] == "0" && f[7] == ns)
        .collect();
    assert!(
        ours.iter()
            .any(|f| f.len() == 9 && f[5] == "NN" && f[3] == f[4] && f[6] == "%"),
        "no node token of robot {ROBOT} in {tokens:#?}"
    );
    for (kind, name, ty) in [
        ("MP", "cmd_vel", &rmw::TWIST),
        ("MP", "odom", &rmw::ODOMETRY),
        ("MP", "plan", &rmw::PATH),
        ("MS", "goal_pose", &rmw::POSE_STAMPED),
    ] {
        let topic = format!("{ns}%{name}");
        assert!(
            ours.iter().any(|f| f.len() == 13
                && f[5] == kind
                && f[9] == topic
                && f[10] == ty.dds
                && f[11] == ty.hash),
            "no {kind} token for {topic} in {tokens:#?}"
        );
    }
}

/// Robot `id`'s last row of trace.csv: (x, y).
fn last_position(out: &Path, id: u64) -> [f64; 2] {
    let trace = std::fs::read_to_string(out.join("trace.csv")).expect("trace.csv");
    trace
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.get(1)?.parse::<u64>().ok()? == id)
                .then(|| Some([f.get(2)?.parse().ok()?, f.get(3)?.parse().ok()?]))?
        })
        .last()
        .expect("robot 1 in trace.csv")
}

#[test]
fn a_ros2_goal_pose_sends_a_robot_of_fleet_run_to_it_and_its_topics_decode() {
    let _g = one_fleet_at_a_time();
    let out = scratch("ros2-fleet");
    let scenario = scenario_variant("paper-sim.toml", &out, &[("duration", "20.0")]);
    let bridge_bin = bridge_bin();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let fleet = spawn_logged(
        Command::new(bin_dir().join("fleet"))
            .arg("run")
            .arg(&scenario)
            .arg("--out")
            .arg(&out)
            .arg("--quiet")
            .args(["--listen", &endpoint]),
        &out.join("fleet.log"),
    );
    wait_listening(port);
    let rt = tokio::runtime::Runtime::new().expect("tokio runtime");
    let ros_port = free_port();
    let ros = rt.block_on(ros_router(ros_port));
    let _bridge = Reap(spawn_logged(
        Command::new(bridge_bin)
            .arg("--scenario")
            .arg(&scenario)
            .args(["--robot", &ROBOT.to_string()])
            .args(["--mode", "peer", "--connect", &endpoint])
            .args(["--connect", &format!("tcp/127.0.0.1:{ros_port}")])
            .arg("--no-multicast-scouting")
            .env("RUST_LOG", "info,zenoh=warn"),
        &out.join("bridge.log"),
    ));
    rt.block_on(talk_ros2(&ros));

    let status = wait(fleet, Duration::from_secs(180));
    assert!(status.success(), "fleet run failed: {status:?}");
    rt.block_on(async { ros.close().await.expect("close") });
    let bridge_log = std::fs::read_to_string(out.join("bridge.log")).unwrap_or_default();
    assert!(
        bridge_log.contains("goal from ROS 2"),
        "bridge log: {bridge_log}"
    );
    let summary = read_json(&out.join("summary.json"));
    let tol = summary["goal_tolerance"].as_f64().unwrap_or(0.05);
    let [x, y] = last_position(&out, ROBOT);
    let d = (x - GOAL[0]).hypot(y - GOAL[1]);
    eprintln!("robot {ROBOT} ended at ({x:.3}, {y:.3}), {d:.3} m from the ROS 2 goal");
    assert!(
        d <= tol,
        "robot {ROBOT} ended at ({x}, {y}), {d} m from the goal {GOAL:?} (tolerance {tol})"
    );
    assert!(
        (x - 1.8).hypot(y - 1.8) > 1.0,
        "robot {ROBOT} went to its scenario goal"
    );
    let robot: &Value = summary["robots"]
        .as_array()
        .and_then(|r| r.iter().find(|r| r["id"].as_u64() == Some(ROBOT)))
        .expect("robot 1 in summary.json");
    assert_eq!(robot["reached"], Value::Bool(true), "{robot:#}");
}
