//! Watchdogs on both sides, through the real pseudo-terminal path: when commands stop the
//! simulated wheels are commanded to zero within the timeout plus one period and come to
//! rest; they drive again when commands resume.
//!
//! Timing is real, so the bounds carry a generous scheduling slack (`SLACK`); the exact
//! timeout arithmetic is tested with a fake clock in `gateway_core.rs` and in
//! `firmware_bridge::watchdog`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic on their own data

mod common;

use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::time::Instant;
use tubefleet_gateway::loopback::{self, Snapshot};
use tubefleet_gateway::serial::SerialTransport;
use tubefleet_gateway::{run, Config};

const SLACK: f64 = 0.15;

fn moving(s: &Snapshot) -> bool {
    s.setpoint[0] != 0.0 && s.setpoint[1] != 0.0
}

/// Seconds from `since` until `pred` holds (polling every 2 ms), or None within `limit`.
async fn time_until(
    rx: &watch::Receiver<Snapshot>,
    since: Instant,
    limit: f64,
    pred: impl Fn(&Snapshot) -> bool,
) -> Option<f64> {
    loop {
        let t = since.elapsed().as_secs_f64();
        if pred(&rx.borrow()) {
            return Some(t);
        }
        if t > limit {
            return None;
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
}

fn start_gateway(
    cfg: &Config,
    path: &str,
) -> (
    mpsc::Sender<tubefleet_proto::Cmd>,
    tokio::task::JoinHandle<()>,
) {
    let transport = SerialTransport::new(path, 115_200, cfg.wheels.encoder_resolution());
    let (cmd_tx, cmd_rx) = mpsc::channel(16);
    let (odom_tx, mut odom_rx) = mpsc::channel(64);
    let cfg = cfg.clone();
    let h = tokio::spawn(async move {
        tokio::spawn(async move { while odom_rx.recv().await.is_some() {} });
        let _ = run::run(&cfg, transport, cmd_rx, odom_tx).await;
    });
    (cmd_tx, h)
}

/// Sends commands at 10 Hz for `secs`; returns when the last was sent.
async fn command_for(tx: &mpsc::Sender<tubefleet_proto::Cmd>, seq: &mut u32, secs: f64) -> Instant {
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    let mut last = Instant::now();
    for _ in 0..(secs / 0.1) as u32 {
        tick.tick().await;
        *seq += 1;
        tx.send(common::cmd(*seq, 0.1, 0.5))
            .await
            .expect("gateway alive");
        last = Instant::now();
    }
    last
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gateway_timeout_stops_the_wheels_and_commands_resume_them() {
    // Firmware watchdog far longer than the gateway's, so only the gateway acts here.
    let cfg = common::config("[loopback]\nfirmware_timeout = 5.0\n");
    let timeout = cfg.timing.command_timeout;
    let period = cfg.timing.control_period;
    let tau = cfg.loopback.wheel_time_constant;
    let sim = loopback::spawn_pty(&cfg).expect("pty");
    let path = sim.path.clone().expect("path").display().to_string();
    let (tx, gw) = start_gateway(&cfg, &path);
    let mut seq = 0;
    let last = command_for(&tx, &mut seq, 1.0).await;
    assert!(
        moving(&sim.snapshot.borrow()),
        "wheels not driven: {:?}",
        *sim.snapshot.borrow()
    );
    let stop = time_until(&sim.snapshot, last, 3.0, |s| !moving(s))
        .await
        .expect("wheels never stopped");
    eprintln!("gateway side: setpoint zero {stop:.3} s after the last cmd (timeout {timeout} s, period {period} s)");
    assert!(stop >= timeout - 0.05, "stopped early, after {stop} s");
    assert!(stop <= timeout + period + SLACK, "stopped after {stop} s");
    let rest = time_until(&sim.snapshot, last, 3.0, |s| s.wheel_speeds == [0.0, 0.0])
        .await
        .expect("never at rest");
    eprintln!(
        "gateway side: wheels at rest {rest:.3} s after the last cmd (wheel time constant {tau} s)"
    );
    assert!(rest <= timeout + period + 10.0 * tau + SLACK);
    // The firmware kept running (its watchdog did not fire): it was the gateway commanding zero.
    assert_eq!(
        sim.snapshot.borrow().state,
        firmware_bridge::FirmwareState::Running
    );

    // Resume.
    let t = Instant::now();
    seq += 1;
    tx.send(common::cmd(seq, 0.1, 0.5))
        .await
        .expect("gateway alive");
    let again = time_until(&sim.snapshot, t, 2.0, moving)
        .await
        .expect("did not resume");
    eprintln!("gateway side: resumed {again:.3} s after the first new cmd");
    assert!(again <= period + SLACK);
    gw.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn firmware_watchdog_stops_the_wheels_when_the_gateway_dies_and_a_new_one_resumes() {
    // Gateway timeout long, so only the firmware watchdog acts when the gateway goes silent.
    let cfg = common::config("[loopback]\nfirmware_timeout = 0.25\nfirmware_period = 0.01\n");
    let fw_timeout = cfg.loopback.firmware_timeout;
    let fw_period = cfg.loopback.firmware_period;
    let sim = loopback::spawn_pty(&cfg).expect("pty");
    let path = sim.path.clone().expect("path").display().to_string();
    let (tx, gw) = start_gateway(&cfg, &path);
    let mut seq = 0;
    command_for(&tx, &mut seq, 1.0).await;
    assert!(moving(&sim.snapshot.borrow()));
    // The gateway process "crashes": no more wheel frames at all.
    gw.abort();
    let died = Instant::now();
    let stop = time_until(&sim.snapshot, died, 3.0, |s| !moving(s))
        .await
        .expect("never stopped");
    eprintln!("firmware side: setpoint zero {stop:.3} s after the gateway died (watchdog {fw_timeout} s, period {fw_period} s)");
    assert!(stop <= fw_timeout + fw_period + cfg.timing.control_period + SLACK);
    assert_eq!(
        sim.snapshot.borrow().state,
        firmware_bridge::FirmwareState::WatchdogStop
    );
    let rest = time_until(&sim.snapshot, died, 3.0, |s| s.wheel_speeds == [0.0, 0.0])
        .await
        .expect("never at rest");
    eprintln!("firmware side: wheels at rest {rest:.3} s after the gateway died");

    // A new gateway (its wheel-command seq restarts at 1) takes over.
    let (tx2, gw2) = start_gateway(&cfg, &path);
    let t = Instant::now();
    let mut seq2 = 0;
    seq2 += 1;
    tx2.send(common::cmd(seq2, 0.1, 0.5))
        .await
        .expect("gateway alive");
    let again = time_until(&sim.snapshot, t, 3.0, moving)
        .await
        .expect("did not resume");
    eprintln!("firmware side: resumed {again:.3} s after the new gateway's first cmd");
    assert_eq!(
        sim.snapshot.borrow().state,
        firmware_bridge::FirmwareState::Running
    );
    gw2.abort();
}
