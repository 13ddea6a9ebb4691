//! The Foxglove live view (`--foxglove`), seen by an independent client: the Python
//! `websockets` package speaking the Foxglove WebSocket protocol (`foxglove_client.py`:
//! the handshake, offering subprotocols `foxglove.sdk.v1` and `foxglove.websocket.v1`,
//! the same protocol under its current and its original name; `serverInfo`, `advertise`,
//! `subscribe`, binary `messageData`).
//!
//! The interpreter is `$TUBEFLEET_PYTHON`, else `/opt/tf-venv/bin/python3` (`.ci/run`
//! installs `websockets` there). Without one that imports `websockets` the tests print
//! why and pass, except under `CI`, where they fail.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::Duration;

use serde_json::Value;
use tubefleet_tests::{
    bin_dir, free_port, one_fleet_at_a_time, scenario_variant, scratch, spawn_logged,
    wait_child as wait,
};

const CLIENT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/foxglove_client.py");

/// The Python with `websockets`, or None when the test is to be skipped (never under CI).
fn client_python() -> Option<PathBuf> {
    tubefleet_tests::python_with("websockets.sync.client", "websockets")
}

/// Runs the client against `url` and returns its report.
fn watch(py: &Path, url: &str, timeout_s: u32, extra: &[&str]) -> Value {
    let o = Command::new(py)
        .arg(CLIENT)
        .arg(url)
        .args(["--timeout", &timeout_s.to_string()])
        .args(extra)
        .output()
        .expect("run foxglove_client.py");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "foxglove client failed: {}{stdout}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("client report {stdout:?}: {e}"))
}

/// Starts `fleet ARGS` with its stderr in `out/fleet.log`.
fn start_fleet(out: &Path, args: &[&std::ffi::OsStr]) -> Child {
    spawn_logged(
        Command::new(bin_dir().join("fleet")).args(args),
        &out.join("fleet.log"),
    )
}

/// Every robot of 1..=4 sent finite poses in `world` that moved by more than `min_move`
/// and `kind` plans of `horizon + 1` finite points.
fn assert_robots_drive(report: &Value, kind: &str, horizon: usize, min_move: f64) {
    let robots = report["robots"].as_object().expect("robots");
    let ids: Vec<&str> = robots.keys().map(String::as_str).collect();
    assert_eq!(ids, ["1", "2", "3", "4"], "{report:#}");
    for (id, r) in robots {
        assert!(r["poses"].as_u64().unwrap_or(0) >= 2, "robot {id}: {r:#}");
        assert_eq!(r["finite"], Value::Bool(true), "robot {id}: {r:#}");
        assert_eq!(r["pose_frames"], serde_json::json!(["world"]), "robot {id}");
        let moved = r["travelled"].as_f64().unwrap_or(0.0);
        assert!(moved >= min_move, "robot {id} moved {moved} m: {r:#}");
        let (first, last) = (&r["first"], &r["last"]);
        let d = (first["x"].as_f64().unwrap_or(f64::NAN) - last["x"].as_f64().unwrap_or(0.0))
            .hypot(first["y"].as_f64().unwrap_or(f64::NAN) - last["y"].as_f64().unwrap_or(0.0));
        assert!(d > 0.0, "robot {id} did not move: {r:#}");
        let plans = &r[kind];
        assert!(
            plans["count"].as_u64().unwrap_or(0) >= 1,
            "robot {id}: no {kind}: {r:#}"
        );
        assert_eq!(plans["finite"], Value::Bool(true), "robot {id}: {r:#}");
        let lengths = plans["lengths"].as_array().expect("lengths");
        assert!(
            lengths
                .iter()
                .all(|l| l.as_u64() == Some(horizon as u64 + 1)),
            "robot {id}: {kind} lengths {lengths:?}, horizon {horizon}"
        );
    }
}

fn assert_channels(report: &Value, plan: &str) {
    let ch = &report["channels"];
    for (topic, schema) in [
        ("/world", "foxglove.SceneUpdate"),
        ("/goals", "foxglove.SceneUpdate"),
        ("/tf", "foxglove.FrameTransform"),
        ("/distances", "tubefleet.Distances"),
        ("/fallbacks", "foxglove.Log"),
        ("/robot_1/pose", "foxglove.PoseInFrame"),
        ("/robot_1/footprint", "foxglove.SceneUpdate"),
        ("/robot_1/tick", "tubefleet.Tick"),
        (plan, "foxglove.PosesInFrame"),
    ] {
        assert_eq!(
            ch[topic],
            serde_json::json!([schema, "json"]),
            "{topic}: {ch:#}"
        );
    }
}

#[test]
fn a_foxglove_client_sees_robots_drive_and_their_plans_during_fleet_run() {
    let Some(py) = client_python() else { return };
    let _g = one_fleet_at_a_time();
    let out = scratch("foxglove-run");
    let scenario = scenario_variant("paper-sim.toml", &out, &[]);
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let fleet = start_fleet(
        &out,
        &[
            "run".as_ref(),
            scenario.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--quiet".as_ref(),
            "--foxglove".as_ref(),
            addr.as_ref(),
        ],
    );
    // The server is up before the children start; tick 0 comes ~5.6 s later, and the
    // robots arrive within the scenario's 10 s.
    let report = watch(&py, &format!("ws://{addr}"), 60, &["--min-move", "0.3"]);
    eprintln!("foxglove client report: {report}");
    let status = wait(fleet, Duration::from_secs(90));
    let log = std::fs::read_to_string(out.join("fleet.log")).unwrap_or_default();
    assert!(status.success(), "fleet run failed: {status:?}\n{log}");
    assert!(
        log.contains(&format!("ws://{addr}")),
        "no live-view line: {log}"
    );
    assert_eq!(report["server_name"], "tubefleet paper-sim", "{report:#}");
    assert_channels(&report, "/robot_1/plan");
    assert_robots_drive(&report, "plan", 30, 0.3);
}

#[test]
fn fleet_sim_live_plays_poses_and_warm_starts_at_real_time() {
    let Some(py) = client_python() else { return };
    let out = scratch("foxglove-sim");
    let scenario = scenario_variant("paper-sim.toml", &out, &[("duration", "4.0")]);
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let sim = start_fleet(
        &out,
        &[
            "sim".as_ref(),
            scenario.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--live".as_ref(),
            "--foxglove".as_ref(),
            addr.as_ref(),
            "--warm-start-every".as_ref(),
            "1".as_ref(),
        ],
    );
    let report = watch(
        &py,
        &format!("ws://{addr}"),
        60,
        &["--min-move", "0.3", "--plan-topic", "warm_start"],
    );
    let status = wait(sim, Duration::from_secs(90));
    let log = std::fs::read_to_string(out.join("fleet.log")).unwrap_or_default();
    assert!(
        status.success(),
        "fleet sim --live failed: {status:?}\n{log}"
    );
    assert_channels(&report, "/robot_1/warm_start");
    assert_robots_drive(&report, "warm_start", 30, 0.3);
}

#[test]
fn a_live_view_port_in_use_is_reported_and_the_run_goes_on() {
    let busy = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let addr = busy.local_addr().expect("addr").to_string();
    let out = scratch("foxglove-busy");
    let scenario = scenario_variant("paper-sim.toml", &out, &[("duration", "1.0")]);
    let o = Command::new(bin_dir().join("fleet"))
        .arg("sim")
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .args(["--foxglove", &addr])
        .output()
        .expect("run fleet sim");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "fleet sim failed: {err}");
    assert!(
        err.contains(&format!("cannot serve the Foxglove live view on {addr}"))
            && err.contains("goes on without a live view"),
        "{err}"
    );
    assert!(out.join("trace.csv").exists() && out.join("run.mcap").exists());
    drop(busy);
}
