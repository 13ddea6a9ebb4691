//! `fleet run deploy/scenarios/paper-hw.toml` (issue 12): the paper's hardware experiment
//! (Sec. IV-B), three unicycles from (0,1), (1,0), (3.5,0) to (3,1), (2.5,2), (2,2.5), as
//! real `agent`, `gateway` and `loopback` processes over Zenoh on loopback. Checks what a
//! user reads in summary.json: every robot reached its goal, the verdict's safety
//! conditions hold in continuous time and at the samples, and the robots ended at the
//! paper's goal poses.

use std::time::Duration;

use serde_json::Value;
use tubefleet_tests::{one_fleet_at_a_time, read_json, scratch, start_fleet_run, wait_child};

/// The paper's goals for robots 1–3 (Sec. IV-B).
const GOALS: [(u64, [f64; 2]); 3] = [(1, [3.0, 1.0]), (2, [2.5, 2.0]), (3, [2.0, 2.5])];

#[test]
fn the_hardware_experiment_arrives_over_zenoh_without_a_violation() {
    let _g = one_fleet_at_a_time();
    let out = scratch("paper-hw-run");
    let scenario = tubefleet_tests::workspace().join("deploy/scenarios/paper-hw.toml");
    let child = start_fleet_run(&scenario, &out, None);
    let status = wait_child(child, Duration::from_secs(150));
    assert!(status.success(), "fleet run failed: {status:?}");

    let summary = read_json(&out.join("summary.json"));
    let robots = summary["robots"].as_array().expect("robots");
    assert_eq!(robots.len(), GOALS.len());
    let tol = summary["goal_tolerance"].as_f64().expect("goal_tolerance");
    for (id, goal) in GOALS {
        let r = robots
            .iter()
            .find(|r| r["id"].as_u64() == Some(id))
            .unwrap_or_else(|| panic!("robot {id} in summary.json"));
        assert_eq!(
            r["reached"],
            Value::Bool(true),
            "robot {id} did not arrive: {r}"
        );
        let d = r["final_distance"].as_f64().expect("final_distance");
        assert!(d <= tol, "robot {id} ended {d} m from {goal:?}");
    }
    let f = &summary["fleet"];
    assert_eq!(f["all_reached"], Value::Bool(true));
    assert_eq!(f["safe"], Value::Bool(true), "{:#}", summary["violations"]);
    assert_eq!(
        summary["violations"].as_array().map(Vec::len),
        Some(0),
        "{:#}",
        summary["violations"]
    );
    let g_min = summary["g_min"].as_f64().expect("g_min");
    for key in ["min_pairwise_distance", "min_pairwise_distance_samples"] {
        let d = f[key].as_f64().expect(key);
        assert!(d >= g_min, "{key} {d} m < g_min {g_min}");
    }
    eprintln!(
        "paper-hw over zenoh: travel times {:?}, closest pair {} m",
        robots.iter().map(|r| &r["travel_time"]).collect::<Vec<_>>(),
        f["min_pairwise_distance"]
    );
}
