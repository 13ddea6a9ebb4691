//! `cmd_vel` of an omni robot: the bridge reads every `cmd` payload as
//! [`tubefleet_proto::OmniCmd`], so a three-wheel robot's lateral velocity appears as
//! `linear.y`, and a unicycle's command (no lateral tail) gives the same `Twist` bytes as
//! before, `linear.y = 0`. Through [`RobotLink`], the core the bridge's `cmd` subscriber
//! calls (`bridge_over_zenoh.rs` covers the zenoh path).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

use tubefleet_proto::{self as proto, Cmd, OmniCmd};
use tubefleet_ros2::bridge::{BridgeConfig, RobotLink};
use tubefleet_ros2::cdr::{self, Twist, Vector3};
use tubefleet_ros2::rmw;

const ROBOT: u32 = 2;

fn link() -> RobotLink {
    let cfg = BridgeConfig {
        fleet: "paper-omni-collision".into(),
        robots: vec![1, ROBOT],
        dt_us: 200_000,
        workspace: [[-0.5, -0.5], [3.5, 3.5]],
        domain: 0,
        ns_prefix: rmw::ros_token("paper-omni-collision").expect("name"),
        world_frame: "map".into(),
    };
    RobotLink::new(&cfg, ROBOT, "0123456789abcdef0123456789abcdef", 0, 1)
}

fn cmd(v: f64, omega: f64) -> Cmd {
    Cmd {
        robot: ROBOT,
        seq: 17,
        stamp_us: 1_765_900_000_000_000,
        v,
        omega,
    }
}

fn twist(x: f64, y: f64, wz: f64) -> Twist {
    let v = |x, y, z| Vector3 { x, y, z };
    Twist {
        linear: v(x, y, 0.0),
        angular: v(0.0, 0.0, wz),
    }
}

#[test]
fn an_omni_command_appears_with_its_lateral_velocity_as_linear_y() {
    let link = link();
    let c = OmniCmd {
        cmd: cmd(0.3, -0.4),
        vy: 0.2,
    };
    let out = link.on_cmd(&proto::encode(&c), 1).expect("published");
    let t: Twist = cdr::decode(&out.payload).expect("a CDR Twist");
    assert_eq!(t, twist(0.3, 0.2, -0.4));
    // Sideways only, backwards-left: the signs come through as they are.
    let c = OmniCmd {
        cmd: cmd(0.0, 0.0),
        vy: -0.45,
    };
    let out = link.on_cmd(&proto::encode(&c), 2).expect("published");
    let t: Twist = cdr::decode(&out.payload).expect("a CDR Twist");
    assert_eq!(t, twist(0.0, -0.45, 0.0));
    let n = link.counts();
    assert_eq!((n.cmd_vel, n.malformed), (2, 0), "{n:?}");
}

#[test]
fn a_unicycle_command_gives_the_same_twist_bytes_as_before_with_linear_y_zero() {
    let link = link();
    let c = cmd(0.25, 0.7);
    let plain = proto::encode(&c);
    // An OmniCmd without a lateral part is the plain Cmd on the wire.
    assert_eq!(proto::encode(&OmniCmd { cmd: c, vy: 0.0 }), plain);
    assert_eq!(proto::encode(&OmniCmd { cmd: c, vy: -0.0 }), plain);
    let out = link.on_cmd(&plain, 1).expect("published");
    // What the bridge published before it read OmniCmd: the Twist (v, 0, 0; 0, 0, ω).
    assert_eq!(out.payload, cdr::encode(&twist(0.25, 0.0, 0.7)));
    let t: Twist = cdr::decode(&out.payload).expect("a CDR Twist");
    assert_eq!(t.linear.y, 0.0);
}

#[test]
fn a_bad_lateral_tail_or_another_robots_command_is_dropped_and_counted() {
    let link = link();
    let plain = proto::encode(&cmd(0.1, 0.0));
    // vy = 0 spelled out (zero is spelled by absence), a short tail, a long one.
    let mut zero_tail = plain.clone();
    zero_tail.extend_from_slice(&0.0f64.to_le_bytes());
    let mut short_tail = plain.clone();
    short_tail.extend_from_slice(&[0x9a, 0x99, 0x99]);
    let mut long_tail = proto::encode(&OmniCmd {
        cmd: cmd(0.1, 0.0),
        vy: 0.1,
    });
    long_tail.push(0);
    for bad in [&zero_tail, &short_tail, &long_tail] {
        assert!(link.on_cmd(bad, 1).is_none(), "{bad:02x?} published");
    }
    let other = OmniCmd {
        cmd: Cmd {
            robot: ROBOT + 1,
            ..cmd(0.1, 0.0)
        },
        vy: 0.2,
    };
    assert!(link.on_cmd(&proto::encode(&other), 1).is_none());
    let n = link.counts();
    assert_eq!((n.cmd_vel, n.malformed, n.spoofed), (0, 3, 1), "{n:?}");
}
