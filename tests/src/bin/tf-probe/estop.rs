//! `tf-probe estop`: the operator's fleet e-stop, measured. At `--engage-at-s` after tick 0
//! it publishes one engage on `tubefleet/<fleet>/estop`, `--hold-s` later one release
//! (a newer sequence), and watches every robot's odometry (the wheel speeds its gateway
//! measures), ground truth and agent status for `--watch-s` after the release. Times are
//! this host's clock against the gateways' stamps and the receipt of statuses; on one
//! machine the clocks agree.
//!
//! Per robot the report says: how fast it drove in the second before the engage; the
//! time from the engage to the first odometry report from which the wheel speeds stay
//! exactly zero until the release (`zero_after_ms`; the encoders are quantised, so a
//! stopped wheel reads 0); odometry reports in the hold and how many of them were not
//! zero after that point (none, when the latch holds); how far its true pose moved
//! between then and the release; its statuses before the engage that reported an e-stop
//! (none, unless someone else stopped the fleet), the time to its first e-stopped status,
//! statuses in the hold that reported none (none, when the latch holds), and the times
//! to its first clear status and to its wheels turning again after the release.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::{json, Value};
use tubefleet_agent::node::now_unix_us;
use tubefleet_agent::scenario::Scenario;
use tubefleet_agent::zconf::ZenohArgs;
use tubefleet_proto::{self as proto, keys, Estop, EstopAction, Odom, Pose2, Status, Truth};

use crate::{each_robot, BoxError};

/// `tf-probe estop` options.
#[derive(Debug, clap::Args)]
pub struct EstopArgs {
    #[arg(long)]
    scenario: PathBuf,
    /// Tick 0 of the fleet's clock [UNIX ms].
    #[arg(long)]
    epoch_unix_ms: u64,
    /// Engage this long after tick 0 [s].
    #[arg(long)]
    engage_at_s: f64,
    /// Release this long after the engage [s].
    #[arg(long)]
    hold_s: f64,
    /// Keep watching this long after the release [s].
    #[arg(long)]
    watch_s: f64,
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// What arrived, per robot, with this host's receipt time [µs].
#[derive(Default)]
struct Seen {
    /// (gateway stamp, v, omega).
    odom: BTreeMap<u32, Vec<(u64, f64, f64)>>,
    /// (gateway stamp, pose).
    truth: BTreeMap<u32, Vec<(u64, Pose2)>>,
    /// (receipt, estop).
    status: BTreeMap<u32, Vec<(u64, bool)>>,
}

fn ms(from: u64, to: u64) -> f64 {
    (to as f64 - from as f64) / 1e3
}

/// Robot `id`'s figures for an engage published at `engage` and a release at `release`.
fn robot_report(g: &Seen, id: u32, engage: u64, release: u64) -> Value {
    let empty = Vec::new();
    let odom = g.odom.get(&id).unwrap_or(&empty);
    let moving = |v: f64, w: f64| v != 0.0 || w != 0.0;
    let speed_before = odom
        .iter()
        .filter(|(t, _, _)| *t + 1_000_000 >= engage && *t < engage)
        .map(|(_, v, _)| v.abs())
        .fold(0.0, f64::max);
    let hold: Vec<&(u64, f64, f64)> = odom
        .iter()
        .filter(|(t, _, _)| *t >= engage && *t < release)
        .collect();
    // The first report of the run of zeros that lasts until the release.
    let zero_from = hold
        .iter()
        .rposition(|(_, v, w)| moving(*v, *w))
        .map_or(0, |i| i + 1);
    let zero_at = hold.get(zero_from).map(|(t, _, _)| *t);
    let first_zero = hold.iter().position(|(_, v, w)| !moving(*v, *w));
    let nonzero_after_first_zero = first_zero.map_or(0, |i| {
        hold[i..].iter().filter(|(_, v, w)| moving(*v, *w)).count()
    });
    let truth = g.truth.get(&id).map_or(&[][..], Vec::as_slice);
    let displacement = zero_at.map(|z| {
        let mut poses = truth.iter().filter(|(t, _)| *t >= z && *t < release);
        poses.next().map_or(0.0, |(_, p0)| {
            poses.fold(0.0, |m: f64, (_, p)| m.max((p.x - p0.x).hypot(p.y - p0.y)))
        })
    });
    let status = g.status.get(&id).map_or(&[][..], Vec::as_slice);
    let before: Vec<_> = status.iter().filter(|(t, _)| *t < engage).collect();
    let first_stopped = status
        .iter()
        .find(|(t, e)| *t >= engage && *e)
        .map(|(t, _)| *t);
    let clear_in_hold = first_stopped.map(|f| {
        status
            .iter()
            .filter(|(t, e)| *t > f && *t < release && !*e)
            .count()
    });
    let first_clear = status
        .iter()
        .find(|(t, e)| *t >= release && !*e)
        .map(|(t, _)| ms(release, *t));
    let turning_again = odom
        .iter()
        .find(|(t, v, w)| *t >= release && moving(*v, *w))
        .map(|(t, _, _)| ms(release, *t));
    json!({
        "speed_before": speed_before,
        "odom_in_hold": hold.len(),
        "zero_after_ms": zero_at.map(|t| ms(engage, t)),
        "first_zero_after_ms": first_zero.map(|i| ms(engage, hold[i].0)),
        "nonzero_after_first_zero": nonzero_after_first_zero,
        "truth_displacement_in_hold_m": displacement,
        "statuses_before_engage": before.len(),
        "estop_statuses_before_engage": before.iter().filter(|(_, e)| *e).count(),
        "status_estop_after_ms": first_stopped.map(|t| ms(engage, t)),
        "clear_statuses_in_hold": clear_in_hold,
        "status_clear_after_release_ms": first_clear,
        "wheels_turn_after_release_ms": turning_again,
    })
}

/// Publishes the engage and the release and writes the report.
pub async fn run(a: &EstopArgs) -> Result<(), BoxError> {
    if !(a.engage_at_s >= 0.0 && a.hold_s > 0.0 && a.watch_s > 0.0) {
        return Err("estop: --engage-at-s must be ≥ 0, --hold-s and --watch-s > 0".into());
    }
    let s = Scenario::from_file(&a.scenario)?;
    let fleet = s.name.clone();
    let session = zenoh::open(zenoh::Config::try_from(&a.zenoh)?).await?;
    let seen = Arc::new(Mutex::new(Seen::default()));
    let odom_key = format!("{}/{fleet}/*/odom", keys::ROOT);
    let _odom = each_robot(&session, &fleet, odom_key, &seen, |g, id, o: Odom| {
        g.odom
            .entry(id)
            .or_default()
            .push((o.stamp_us, o.v, o.omega));
    })
    .await?;
    let _truth = each_robot(
        &session,
        &fleet,
        keys::all_truth(&fleet),
        &seen,
        |g, id, t: Truth| {
            g.truth.entry(id).or_default().push((t.stamp_us, t.pose));
        },
    )
    .await?;
    let _status = each_robot(
        &session,
        &fleet,
        keys::all_status(&fleet),
        &seen,
        |g, id, st: Status| {
            g.status
                .entry(id)
                .or_default()
                .push((now_unix_us(), st.estop));
        },
    )
    .await?;
    let publ = session.declare_publisher(keys::estop(&fleet)).await?;
    let until = |t_us: u64| async move {
        let now = now_unix_us();
        if t_us > now {
            tokio::time::sleep(Duration::from_micros(t_us - now)).await;
        }
    };
    let epoch_us = a.epoch_unix_ms * 1000;
    until(epoch_us + (a.engage_at_s * 1e6) as u64).await;
    let send = |action: EstopAction| {
        let now = now_unix_us();
        let msg = Estop {
            fleet: proto::fleet_tag(&fleet),
            // The wall clock in 10 ms steps, as the `estop` tool numbers them.
            seq: (now / 10_000) as u32,
            action,
            stamp_us: now,
        };
        (now, proto::encode(&msg))
    };
    let (engage, bytes) = send(EstopAction::Engage);
    publ.put(bytes).await?;
    until(engage + (a.hold_s * 1e6) as u64).await;
    let (release, bytes) = send(EstopAction::Release);
    publ.put(bytes).await?;
    until(release + (a.watch_s * 1e6) as u64).await;
    let peers = session.info().peers_zid().await.count();
    let robots: serde_json::Map<String, Value> = {
        let g = seen.lock().map_err(|_| "poisoned")?;
        s.robots
            .iter()
            .map(|r| (r.id.to_string(), robot_report(&g, r.id, engage, release)))
            .collect()
    };
    let report = json!({
        "engage_unix_us": engage,
        "release_unix_us": release,
        "engage_after_tick0_s": ms(epoch_us, engage) / 1e3,
        "peers": peers,
        "robots": robots,
    });
    std::fs::write(&a.out, serde_json::to_string_pretty(&report)?)?;
    let _ = session.close().await;
    Ok(())
}
