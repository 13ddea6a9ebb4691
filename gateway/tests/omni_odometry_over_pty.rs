//! A three-wheel omni robot, gateway + loopback simulator over a real pseudo-terminal
//! (`Command3` out, `Encoders3` back): a sideways move, a rotation in place, and a
//! constant body twist give odometry within 1 cm of the motion the simulator integrated,
//! and of the motion commanded.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;

use std::time::Duration;

use tokio::sync::mpsc;
use tubefleet_gateway::loopback::{self, Loopback};
use tubefleet_gateway::serial::SerialTransport;
use tubefleet_gateway::{run, Config};
use tubefleet_proto as proto;

struct Robot {
    sim: Loopback,
    cmds: mpsc::Sender<proto::OmniCmd>,
    odom: mpsc::Receiver<proto::Odom>,
    seq: u32,
    gateway: tokio::task::JoinHandle<()>,
}

impl Robot {
    async fn start(cfg: Config) -> Self {
        let sim = loopback::spawn_pty(&cfg).expect("pseudo-terminal");
        let path = sim.path.clone().expect("pty path").display().to_string();
        let transport = SerialTransport::new(path, 115_200, cfg.wheels.encoder_resolution());
        let (cmds, cmd_rx) = mpsc::channel(16);
        let (odom_tx, mut odom) = mpsc::channel(4096);
        let gateway = tokio::spawn(async move {
            let _ = run::run(&cfg, transport, cmd_rx, odom_tx).await;
        });
        let first = tokio::time::timeout(Duration::from_secs(10), odom.recv()).await;
        assert!(matches!(first, Ok(Some(_))), "no odometry from the gateway");
        Self {
            sim,
            cmds,
            odom,
            seq: 0,
            gateway,
        }
    }

    /// Commands (v_x, v_y, ω) at 10 Hz for `secs`, then zero, and lets the wheels settle;
    /// the latest odometry and the true pose.
    async fn drive(&mut self, twist: [f64; 3], secs: f64) -> (proto::Odom, [f64; 3]) {
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        for _ in 0..(secs / 0.1).round() as u32 {
            tick.tick().await;
            self.seq += 1;
            let c = common::omni_cmd(self.seq, twist[0], twist[1], twist[2]);
            self.cmds.send(c).await.expect("gateway alive");
        }
        tick.tick().await;
        self.seq += 1;
        let stop = common::omni_cmd(self.seq, 0.0, 0.0, 0.0);
        self.cmds.send(stop).await.expect("gateway alive");
        tokio::time::sleep(Duration::from_millis(600)).await;
        let mut last = None;
        while let Ok(o) = self.odom.try_recv() {
            last = Some(o);
        }
        (last.expect("odometry"), self.sim.snapshot.borrow().pose)
    }
}

impl Drop for Robot {
    fn drop(&mut self) {
        self.gateway.abort();
    }
}

fn dist(p: &proto::Pose2, q: (f64, f64)) -> f64 {
    (p.x - q.0).hypot(p.y - q.1)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sideways_move_and_a_rotation_in_place_are_measured_within_a_centimetre() {
    let mut robot = Robot::start(common::omni_config("")).await;
    // 0.15 m/s to the left for 3 s: about 0.45 m along y, nothing along x, no turn.
    let (o, truth) = robot.drive([0.0, 0.15, 0.0], 3.0).await;
    let p = o.pose;
    let e_truth = dist(&p, (truth[0], truth[1]));
    eprintln!(
        "sideways: odom ({:.4}, {:.4}, {:.4}) truth ({:.4}, {:.4}, {:.4}); |odom − truth| = {:.2} mm",
        p.x, p.y, p.theta, truth[0], truth[1], truth[2], e_truth * 1e3
    );
    assert!(e_truth < 0.01, "odometry {e_truth} m from the true pose");
    assert!(p.x.abs() < 0.01, "drifted {} m along x", p.x);
    assert!(p.theta.abs() < 0.01, "turned {} rad", p.theta);
    assert!(
        p.y > 0.8 * 0.45 && p.y < 1.05 * 0.45,
        "moved {} m sideways",
        p.y
    );
    // Then 1 rad/s for 2 s in place: the position stays, the heading turns ~2 rad.
    let before = (p.x, p.y);
    let (o, truth) = robot.drive([0.0, 0.0, 1.0], 2.0).await;
    let q = o.pose;
    let e_truth = dist(&q, (truth[0], truth[1]));
    let moved = dist(&q, before);
    eprintln!(
        "rotation: odom ({:.4}, {:.4}, {:.4}) truth ({:.4}, {:.4}, {:.4}); |odom − truth| = {:.2} mm, moved {:.2} mm",
        q.x, q.y, q.theta, truth[0], truth[1], truth[2], e_truth * 1e3, moved * 1e3
    );
    assert!(e_truth < 0.01, "odometry {e_truth} m from the true pose");
    assert!(
        moved < 0.01,
        "the centre moved {moved} m while rotating in place"
    );
    assert!(
        (q.theta - truth[2]).abs() < 0.01,
        "heading {} vs {}",
        q.theta,
        truth[2]
    );
    assert!(
        q.theta > 0.8 * 2.0 && q.theta < 1.05 * 2.0,
        "turned {} rad",
        q.theta
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_constant_body_twist_lands_on_the_analytic_circle() {
    let mut robot = Robot::start(common::omni_config("")).await;
    let (vx, vy, w) = (0.1, 0.1, 0.5);
    let (o, truth) = robot.drive([vx, vy, w], 4.0).await;
    let p = o.pose;
    // A constant body twist from the origin at heading 0 reaches, at heading θ,
    // ((sin θ·v_x + (cos θ − 1)·v_y)/ω, ((1 − cos θ)·v_x + sin θ·v_y)/ω); the wheels' common
    // lag only slows the motion along that circle.
    let th = p.theta;
    let circle = (
        (th.sin() * vx + (th.cos() - 1.0) * vy) / w,
        ((1.0 - th.cos()) * vx + th.sin() * vy) / w,
    );
    let e_circle = dist(&p, circle);
    let e_truth = dist(&p, (truth[0], truth[1]));
    eprintln!(
        "twist: odom ({:.4}, {:.4}, {:.4}) truth ({:.4}, {:.4}, {:.4}); |odom − circle| = {:.2} mm, |odom − truth| = {:.2} mm",
        p.x, p.y, p.theta, truth[0], truth[1], truth[2], e_circle * 1e3, e_truth * 1e3
    );
    assert!(
        e_circle < 0.01,
        "odometry {e_circle} m from the analytic circle"
    );
    assert!(e_truth < 0.01, "odometry {e_truth} m from the true pose");
    assert!(th > 0.8 * w * 4.0 && th < 1.05 * w * 4.0, "turned {th} rad");
    // Odometry reports the forward body velocity; at rest now.
    assert!(o.v.abs() < 1e-3 && o.omega.abs() < 1e-3, "{o:?}");
}
