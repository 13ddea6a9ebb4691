//! `goal_tolerance` is a reporting key: it decides what counts as arrived (travel time,
//! the verdict), never what the robots do. The same scenario with two tolerances gives
//! the same states and inputs, tick for tick. In lock step `solve_budget` is one too (the
//! networked agents enforce it: `tests/tests/solve_budget.rs`).

use tubefleet_agent::scenario::Scenario;
use tubefleet_agent::sim::{self, SimOptions};

#[test]
fn the_goal_tolerance_does_not_change_what_the_robots_do() {
    let path = format!(
        "{}/../deploy/scenarios/paper-sim.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let base = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let run = |tol: f64| {
        let mut s = base.clone();
        s.goal_tolerance = tol;
        sim::run(&s, SimOptions::default()).unwrap_or_else(|e| panic!("{e}"))
    };
    let (a, b) = (run(0.05), run(0.5));
    assert_eq!(a.records.len(), b.records.len());
    assert!(!a.records.is_empty());
    for (ra, rb) in a.records.iter().zip(&b.records) {
        assert_eq!((ra.k, ra.robot), (rb.k, rb.robot));
        assert_eq!(
            ra.x, rb.x,
            "tick {} robot {}: states differ",
            ra.k, ra.robot
        );
        assert_eq!(
            ra.u, rb.u,
            "tick {} robot {}: inputs differ",
            ra.k, ra.robot
        );
    }
}

/// `solve_budget` is enforced by the networked agents only: in lock step it is a
/// reporting key too. A budget every solve exceeds changes no state, input or status;
/// the summary counts the robot-ticks over it by their measured solve times.
#[test]
fn the_solve_budget_does_not_change_what_the_robots_do_in_lock_step() {
    use tubefleet_agent::realtime::over_budget_ticks;
    use tubefleet_agent::summary::Summary;
    let path = format!(
        "{}/../deploy/scenarios/paper-sim.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut base = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    base.duration = 3.0;
    let run = |budget: Option<f64>| {
        let mut s = base.clone();
        s.solve_budget = budget;
        s.validate().unwrap_or_else(|e| panic!("{e}"));
        sim::run(&s, SimOptions::default()).unwrap_or_else(|e| panic!("{e}"))
    };
    let (a, b) = (run(None), run(Some(1e-9)));
    assert_eq!(a.records.len(), b.records.len());
    for (ra, rb) in a.records.iter().zip(&b.records) {
        assert_eq!((ra.k, ra.robot), (rb.k, rb.robot));
        assert_eq!((ra.x, ra.u, ra.status), (rb.x, rb.u, rb.status));
    }
    assert_eq!(a.plans, b.plans);
    let (sb, _) = Summary::new(&b);
    assert!((sb.fleet.solve_budget_ms - 1e-6).abs() < 1e-15);
    let by_hand = b
        .records
        .iter()
        .filter(|r| r.stage1_ms + r.stage2_ms > sb.fleet.solve_budget_ms)
        .count();
    assert_eq!(sb.fleet.over_budget_ticks, by_hand);
    assert_eq!(over_budget_ticks(&b.scenario, &b.records), by_hand);
    let (sa, _) = Summary::new(&a);
    assert_eq!(sa.fleet.solve_budget_ms, 100.0);
}
