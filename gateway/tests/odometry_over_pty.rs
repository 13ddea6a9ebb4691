//! Gateway + loopback simulator over a real pseudo-terminal: a constant (v, ω) for 5 s gives
//! odometry on the analytic arc, and truth and odometry diverge only as far as the
//! disturbance bound allows.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;

use std::time::Duration;

use tokio::sync::mpsc;
use tubefleet_gateway::loopback;
use tubefleet_gateway::serial::SerialTransport;
use tubefleet_gateway::{run, Config};
use tubefleet_proto as proto;

const V: f64 = 0.2;
const OMEGA: f64 = 0.5;
const DRIVE: f64 = 5.0;

struct Outcome {
    odom: proto::Odom,
    truth: [f64; 3],
    sim_time: f64,
}

/// Drives (V, OMEGA) for DRIVE seconds at 10 Hz, stops, lets the wheels settle.
async fn drive(cfg: Config) -> Outcome {
    let sim = loopback::spawn_pty(&cfg).expect("pseudo-terminal");
    let path = sim.path.clone().expect("pty path").display().to_string();
    let transport = SerialTransport::new(path, 115_200, cfg.wheels.encoder_resolution());
    let (cmd_tx, cmd_rx) = mpsc::channel(16);
    let (odom_tx, mut odom_rx) = mpsc::channel(4096);
    let gcfg = cfg.clone();
    let gw = tokio::spawn(async move { run::run(&gcfg, transport, cmd_rx, odom_tx).await });
    // Let the gateway open the port and take its odometry reference.
    let first = tokio::time::timeout(Duration::from_secs(10), odom_rx.recv()).await;
    assert!(matches!(first, Ok(Some(_))), "no odometry from the gateway");
    let steps = (DRIVE / 0.1) as u32;
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    for seq in 1..=steps {
        tick.tick().await;
        cmd_tx
            .send(common::cmd(seq, V, OMEGA))
            .await
            .expect("gateway alive");
    }
    tick.tick().await;
    cmd_tx
        .send(common::cmd(steps + 1, 0.0, 0.0))
        .await
        .expect("gateway alive");
    tokio::time::sleep(Duration::from_millis(600)).await;
    let mut last = None;
    while let Ok(o) = odom_rx.try_recv() {
        last = Some(o);
    }
    let snap = *sim.snapshot.borrow();
    gw.abort();
    Outcome {
        odom: last.expect("odometry"),
        truth: snap.pose,
        sim_time: snap.time,
    }
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn constant_twist_for_5_s_lands_on_the_analytic_arc() {
    let out = drive(common::config("")).await;
    let p = out.odom.pose;
    // The arc of radius V/OMEGA from the origin, evaluated at the heading reached.
    let r = V / OMEGA;
    let th = p.theta;
    let arc = (r * th.sin(), r * (1.0 - th.cos()));
    let err_arc = dist((p.x, p.y), arc);
    let err_truth = dist((p.x, p.y), (out.truth[0], out.truth[1]));
    eprintln!(
        "odom ({:.4}, {:.4}, {:.4}) truth ({:.4}, {:.4}, {:.4}); |odom - arc| = {:.2} mm, |odom - truth| = {:.2} mm",
        p.x, p.y, p.theta, out.truth[0], out.truth[1], out.truth[2], err_arc * 1e3, err_truth * 1e3
    );
    assert!(err_arc < 0.01, "odometry {err_arc} m from the analytic arc");
    assert!(
        err_truth < 0.01,
        "odometry {err_truth} m from the true pose"
    );
    // It really drove most of the commanded turn (lag and start-up cost a little).
    let turned = th;
    assert!(
        turned > 0.8 * OMEGA * DRIVE && turned < 1.05 * OMEGA * DRIVE,
        "turned {turned} rad"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn truth_and_odometry_diverge_within_the_disturbance_bound() {
    let w: [f64; 3] = [1e-3, 1e-3, 5e-4];
    let h: f64 = 0.2;
    let out = drive(common::config(&format!(
        "[loopback]\ndisturbance = [{}, {}, {}]\ndt = {h}\nseed = 7\n",
        w[0], w[1], w[2]
    )))
    .await;
    let p = out.odom.pose;
    let n = (out.sim_time / h).floor();
    // Each period adds |d_xy| ≤ ‖(w̄x, w̄y)‖ directly, and a heading error e_θ,k ≤ k·w̄θ turns
    // into at most V·h·e_θ,k of position error per period: sum over the n periods.
    let bound_xy = n * w[0].hypot(w[1]) + V * h * w[2] * n * (n + 1.0) / 2.0 + 0.01;
    let bound_th = n * w[2] + 0.005;
    let e_xy = dist((p.x, p.y), (out.truth[0], out.truth[1]));
    let e_th = (p.theta - out.truth[2]).abs();
    eprintln!(
        "after {n} disturbance periods: |truth - odom| = {:.2} mm (bound {:.2} mm), heading {:.5} rad (bound {:.5})",
        e_xy * 1e3, bound_xy * 1e3, e_th, bound_th
    );
    assert!(e_xy <= bound_xy, "position divergence {e_xy} > {bound_xy}");
    assert!(e_th <= bound_th, "heading divergence {e_th} > {bound_th}");
    assert!(e_xy > 1e-4, "the disturbance had no effect ({e_xy} m)");
}
