//! A three-wheel omni robot on the in-memory CAN bus: three ODrive axes (CANSimple) against
//! a scripted bus, the gateway loop against the loopback's three ODrive axes, and our own
//! CAN protocol (`Command3`, three-frame encoder reports) against the loopback firmware.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;

use std::time::Duration;

use firmware_bridge::can::CanFrame;
use firmware_bridge::odrive::{self, EncoderEstimates, ToOdrive};
use tokio::sync::mpsc;
use tubefleet_gateway::can::{CanBus, CanTransport, MemBus, MemPort};
use tubefleet_gateway::config::{CanProtocol, Omni3Wheels, Wheels};
use tubefleet_gateway::kinematics::WheelVec;
use tubefleet_gateway::loopback::{self, Loopback};
use tubefleet_gateway::run;
use tubefleet_gateway::transport::{Feedback, Transport};
use tubefleet_proto as proto;

const NODES: [u8; 3] = [3, 4, 5];
const TAU: f64 = std::f64::consts::TAU;

async fn recv_frame(port: &mut MemPort) -> CanFrame {
    tokio::time::timeout(Duration::from_secs(1), port.recv())
        .await
        .expect("frame")
        .expect("bus")
}

async fn feedback<T: Transport>(tr: &mut T) -> Feedback {
    tokio::time::timeout(Duration::from_secs(1), tr.recv())
        .await
        .expect("feedback")
        .expect("ok")
}

fn heartbeat(node: u8, axis_state: u8) -> CanFrame {
    odrive::heartbeat(
        node,
        &odrive::Heartbeat {
            axis_error: 0,
            axis_state,
            procedure_result: 0,
            trajectory_done: false,
        },
    )
    .expect("frame")
}

fn input_vel(node: u8, f: &CanFrame) -> Option<f32> {
    match odrive::decode_to_odrive(node, f) {
        Ok(Some(ToOdrive::InputVel { vel, .. })) => Some(vel),
        _ => None,
    }
}

/// The next Set_Input_Vel on the bus (node, turns/s), skipping arming frames (a slow
/// machine may see a re-arm attempt of an axis still idle).
async fn next_vel(port: &mut MemPort) -> (u8, f32) {
    loop {
        let f = recv_frame(port).await;
        if let Some(hit) = NODES.iter().find_map(|&n| input_vel(n, &f).map(|v| (n, v))) {
            return hit;
        }
    }
}

#[tokio::test]
async fn three_odrive_axes_get_their_wheel_speeds_and_report_three_angles() {
    let bus = MemBus::new();
    let mut axes = bus.port();
    let mut tr = CanTransport::new(bus.port(), CanProtocol::Odrive3 { nodes: NODES }, 4096);
    let speeds = WheelVec::three([1.0, -2.0, 0.5]);
    // Nothing heard yet: three zero setpoints, one per node, nothing armed.
    tr.send(speeds).await.expect("send");
    for n in NODES {
        assert_eq!(next_vel(&mut axes).await, (n, 0.0));
    }
    // All three heartbeat IDLE: armed; then CLOSED_LOOP_CONTROL.
    for n in NODES {
        axes.send(&heartbeat(n, 1)).await.expect("send");
        assert!(matches!(feedback(&mut tr).await, Feedback::Odrive { node, .. } if node == n));
    }
    tr.send(speeds).await.expect("send");
    let mut armed = Vec::new();
    for _ in 0..6 {
        armed.push(recv_frame(&mut axes).await);
    }
    for (i, n) in NODES.iter().enumerate() {
        assert_eq!(
            odrive::decode_to_odrive(*n, &armed[i]).expect("ok"),
            Some(ToOdrive::AxisState(8)),
            "arming node {n}"
        );
        assert_eq!(input_vel(*n, &armed[3 + i]), Some(0.0), "still zero");
    }
    // Two of three in closed loop is not enough.
    for n in &NODES[..2] {
        axes.send(&heartbeat(*n, 8)).await.expect("send");
        let _ = feedback(&mut tr).await;
    }
    tr.send(speeds).await.expect("send");
    for n in NODES {
        assert_eq!(next_vel(&mut axes).await, (n, 0.0));
    }
    axes.send(&heartbeat(NODES[2], 8)).await.expect("send");
    let _ = feedback(&mut tr).await;
    // Now each axis gets its wheel's speed in turns/s (the signs are the kinematics').
    tr.send(speeds).await.expect("send");
    for (n, w) in NODES.into_iter().zip([1.0, -2.0, 0.5]) {
        let f = recv_frame(&mut axes).await;
        assert_eq!(
            f.id(),
            u16::from(n) << 5 | 0x0D,
            "Set_Input_Vel of node {n}"
        );
        assert_eq!(input_vel(n, &f), Some((w / TAU) as f32));
    }
    // A sample once every axis has reported: 1, −0.5 and 2 turns.
    for (n, turns) in NODES.into_iter().zip([1.0f32, -0.5, 2.0]) {
        let f = odrive::encoder_estimates(
            n,
            &EncoderEstimates {
                pos: turns,
                vel: 0.0,
            },
        );
        axes.send(&f.expect("frame")).await.expect("send");
    }
    let Feedback::Wheels { angles, .. } = feedback(&mut tr).await else {
        panic!("no wheel sample")
    };
    assert_eq!(angles, [TAU, -0.5 * TAU, 2.0 * TAU]);
}

struct Run {
    sim: Loopback,
    cmds: mpsc::Sender<proto::OmniCmd>,
    odom: mpsc::Receiver<proto::Odom>,
    gateway: tokio::task::JoinHandle<()>,
}

impl Run {
    /// Commands `twist` at 10 Hz for `secs`, then zero; the latest odometry, the true pose,
    /// and the motor controller's wheel setpoints just before the stop.
    async fn drive(&mut self, twist: [f64; 3], secs: f64) -> (proto::Odom, [f64; 3], WheelVec) {
        for seq in 1..=(secs / 0.1).round() as u32 {
            let c = common::omni_cmd(seq, twist[0], twist[1], twist[2]);
            self.cmds.send(c).await.expect("gateway alive");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let moving = self.sim.snapshot.borrow().setpoint;
        let stop = common::omni_cmd(10_000, 0.0, 0.0, 0.0);
        self.cmds.send(stop).await.expect("gateway alive");
        tokio::time::sleep(Duration::from_millis(500)).await;
        let mut last = None;
        while let Ok(o) = self.odom.try_recv() {
            last = Some(o);
        }
        (
            last.expect("odometry"),
            self.sim.snapshot.borrow().pose,
            moving,
        )
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        self.gateway.abort();
    }
}

fn start<B: CanBus + 'static>(
    cfg: &tubefleet_gateway::Config,
    sim: Loopback,
    tr: CanTransport<B>,
) -> Run {
    let (cmds, cmd_rx) = mpsc::channel(16);
    let (odom_tx, odom) = mpsc::channel(4096);
    let gcfg = cfg.clone();
    let gateway = tokio::spawn(async move {
        let _ = run::run(&gcfg, tr, cmd_rx, odom_tx).await;
    });
    Run {
        sim,
        cmds,
        odom,
        gateway,
    }
}

fn check_sideways(odom: &proto::Odom, truth: [f64; 3], label: &str) {
    let p = odom.pose;
    let err = (p.x - truth[0]).hypot(p.y - truth[1]);
    eprintln!(
        "{label}: odom ({:.4}, {:.4}, {:.4}) truth ({:.4}, {:.4}, {:.4}) error {:.2} mm",
        p.x,
        p.y,
        p.theta,
        truth[0],
        truth[1],
        truth[2],
        err * 1e3
    );
    assert!(
        p.y > 0.15 && p.x.abs() < 0.01 && p.theta.abs() < 0.01,
        "{p:?}"
    );
    assert!(err < 0.01, "odometry {err} m from the true pose");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_omni_robot_on_three_loopback_odrive_axes_drives_sideways() {
    // Wheel 1 mounted mirrored: the kinematics flip it, the axes never see a sign.
    let cfg = common::omni_config("[loopback]\nfirmware_timeout = 0.25\n");
    let cfg = tubefleet_gateway::Config {
        wheels: Wheels::Omni3(Omni3Wheels {
            directions: [1, -1, 1],
            ..match cfg.wheels {
                Wheels::Omni3(w) => w,
                Wheels::Diff(_) => unreachable!(),
            }
        }),
        ..cfg
    };
    let bus = MemBus::new();
    let sim = loopback::spawn_odrive_axes(&cfg, bus.port(), &NODES.map(|n| (n, 1)));
    let tr = CanTransport::with_wheels(bus.port(), CanProtocol::Odrive3 { nodes: NODES }, 4096, 3);
    let mut run = start(&cfg, sim, tr);
    // Arming takes a heartbeat (100 ms) and a re-check, well within the 2 s.
    let (o, truth, moving) = run.drive([0.0, 0.2, 0.0], 2.0).await;
    check_sideways(&o, truth, "ODrive x3");
    // +v_y turns wheels 1 and 2 clockwise about the centre (cos 120° = cos 240° < 0), so
    // the mirrored axis 1 turns forward and axis 2 backward: 0.2·cos α_i/0.03 = ±3.33 rad/s.
    eprintln!("ODrive x3: axis setpoints while moving {moving:?} rad/s");
    let want = [20.0 / 3.0, 10.0 / 3.0, -10.0 / 3.0];
    assert!(
        moving.iter().zip(want).all(|(m, w)| (m - w).abs() < 1e-3),
        "{moving:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_omni_robot_on_our_can_protocol_drives_sideways() {
    let cfg = common::omni_config("");
    let bus = MemBus::new();
    let sim = loopback::spawn_can(&cfg, bus.port(), 7);
    let tr = CanTransport::with_wheels(bus.port(), CanProtocol::Tubefleet { node: 7 }, 4096, 3);
    let mut run = start(&cfg, sim, tr);
    let (o, truth, moving) = run.drive([0.0, 0.2, 0.0], 2.0).await;
    check_sideways(&o, truth, "CAN x3");
    // The firmware's setpoints, 10 mrad/s units on the wire: 6.67, −3.33, −3.33.
    let want = [20.0 / 3.0, -10.0 / 3.0, -10.0 / 3.0];
    assert!(
        moving.iter().zip(want).all(|(m, w)| (m - w).abs() < 0.006),
        "{moving:?}"
    );
}
