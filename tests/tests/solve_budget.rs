//! The scenario's `solve_budget` is enforced by the agents of `fleet run`: with a budget
//! that no solve can keep (1 ns), every tick that would solve falls back for it
//! (`OverBudget`) and commands the shifted previous plan, so the robots stand at their
//! starts, nothing unsafe happens, and `summary.json` counts the ticks over the budget.
//! (Lock step counts without enforcing: `agent/tests/reporting_keys.rs`.)

use std::time::Duration;

use serde_json::Value;
use tubefleet_tests::{one_fleet_at_a_time, read_json, scratch, start_fleet_run, wait_child};

#[test]
fn a_budget_no_solve_can_keep_makes_every_agent_fall_back_for_it_safely() {
    let _g = one_fleet_at_a_time();
    let out = scratch("solve-budget");
    let base = tubefleet_tests::workspace().join("deploy/scenarios/paper-sim.toml");
    let text = std::fs::read_to_string(&base).expect("paper-sim.toml");
    assert!(
        text.contains("\nduration = 10.0\n"),
        "paper-sim.toml changed"
    );
    let text = text.replace(
        "\nduration = 10.0\n",
        "\nduration = 3.0\nsolve_budget = 1e-9\n",
    );
    let scenario = out.join("paper-sim.toml");
    std::fs::write(&scenario, text).expect("write scenario");
    let status = wait_child(
        start_fleet_run(&scenario, &out, None),
        Duration::from_secs(90),
    );
    assert!(status.success(), "fleet run failed: {status:?}");
    let summary = read_json(&out.join("summary.json"));
    let f = &summary["fleet"];
    let budget = f["solve_budget_ms"].as_f64().expect("solve_budget_ms");
    assert!((budget - 1e-6).abs() < 1e-15, "{budget}");
    let reasons: Vec<&str> = summary["fallbacks"]
        .as_array()
        .expect("fallbacks")
        .iter()
        .filter_map(|e| e["reason"].as_str())
        .collect();
    let over = reasons.iter().filter(|r| **r == "OverBudget").count();
    // Every tick after the announcing one tries to solve; one whose neighbour's plan
    // has not arrived yet holds its course before it gets that far.
    assert!(over > 0, "no tick fell back for the budget: {reasons:?}");
    assert!(
        reasons
            .iter()
            .all(|r| *r == "OverBudget" || *r == "NeighbourLate"),
        "{reasons:?}"
    );
    let counted = f["over_budget_ticks"].as_u64().expect("over_budget_ticks");
    assert!(counted as usize >= over, "{counted} < {over}");
    // Standing still is safe: the samples keep every clearance.
    let g_min = summary["g_min"].as_f64().expect("g_min");
    let d = f["min_pairwise_distance_samples"]
        .as_f64()
        .expect("distance");
    assert!(d >= g_min, "closest pair {d} m < g_min {g_min}");
    let d_safe = summary["d_safe"].as_f64().expect("d_safe");
    if let Some(c) = f["min_obstacle_clearance_samples"].as_f64() {
        assert!(c >= d_safe, "obstacle clearance {c} m < d_safe {d_safe}");
    }
    let robots = summary["robots"].as_array().expect("robots");
    assert!(robots.iter().all(|r| r["reached"] == Value::Bool(false)));
    let _ = std::fs::remove_dir_all(&out);
}
