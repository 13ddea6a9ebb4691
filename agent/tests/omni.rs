//! The paper's case study 2 on three-wheel omnidirectional robots (`model = "omni3"`):
//! the scenario files parse with the paper's parameters and our fixed poses, and in lock
//! step every robot arrives with nothing violated (in continuous time, the wheel limits
//! included); the connectivity pairs stay within ξ, which they would not without the
//! constraint.

use tubefleet_agent::metrics::evaluate;
use tubefleet_agent::scenario::{ModelName, Scenario};
use tubefleet_agent::sim::{self, SimOptions};
use tubefleet_mpc::RobotModel;

fn scenario(name: &str) -> Scenario {
    let path = format!(
        "{}/../deploy/scenarios/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    Scenario::from_file(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// Runs `s` in lock step and checks the outcome a user would: every robot arrives, no
/// violation (separation, clearance, inputs within the wheel limits, workspace).
fn arrives_without_violations(s: &Scenario) -> tubefleet_agent::metrics::Metrics {
    let r = sim::run(s, SimOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    let m = evaluate(s, &r.records, &r.final_states);
    assert!(
        m.all_reached(),
        "{}: not every robot arrived: {:?}",
        s.name,
        m.robots
    );
    let v = m.violations(s);
    assert!(v.is_empty(), "{}: violations: {v:?}", s.name);
    assert!(
        m.min_pairwise_distance >= s.g_min,
        "{}",
        m.min_pairwise_distance
    );
    // The robots do use their lateral input (an omni robot need not turn to drive).
    assert!(
        r.records.iter().any(|t| t.u[2].abs() > 0.05),
        "{}: no lateral motion",
        s.name
    );
    // Every applied input keeps every wheel within its limit.
    let RobotModel::Omni3(o) = s.robot_model() else {
        panic!("{}: not an omni scenario", s.name)
    };
    for t in &r.records {
        for w in o.wheel_speeds(&t.u) {
            assert!(
                w.abs() <= o.wheel_speed_max + 1e-9,
                "{}: wheel at {w}",
                s.name
            );
        }
    }
    m
}

#[test]
fn omni_scenarios_use_the_papers_parameters_and_fixed_poses() {
    for (name, n) in [
        ("paper-omni-connectivity-xi1.5", 3),
        ("paper-omni-connectivity-xi2.0", 3),
        ("paper-omni-collision", 4),
    ] {
        let s = scenario(name);
        assert_eq!(s.model, ModelName::Omni3, "{name}");
        assert_eq!(s.robots.len(), n, "{name}");
        assert_eq!((s.dt, s.horizon), (0.2, 30), "{name}");
        assert_eq!((s.q, s.r), ([1.0, 5.0, 0.5], [0.5, 0.05]), "{name}");
        assert_eq!(s.disturbance, [1e-3, 1e-3, 5e-4], "{name}");
        assert_eq!((s.g_min, s.d_safe, s.delta), (0.25, 0.05, 0.06), "{name}");
        assert_eq!(s.consistency, [0.35, 0.35, 0.6], "{name}");
        assert_eq!((s.terminal_shrink, s.terminal_min), (0.97, 1e-8), "{name}");
    }
    // Collision: antipodal, every goal the start mirrored through (1.5, 1.5).
    for r in &scenario("paper-omni-collision").robots {
        assert!((r.start[0] + r.goal[0] - 3.0).abs() < 1e-12);
        assert!((r.start[1] + r.goal[1] - 3.0).abs() < 1e-12);
    }
}

#[test]
fn omni_collision_scenario_arrives_without_violations() {
    arrives_without_violations(&scenario("paper-omni-collision"));
}

#[test]
fn omni_connectivity_scenarios_arrive_without_violations_and_keep_the_pairs() {
    for (name, xi) in [
        ("paper-omni-connectivity-xi1.5", 1.5),
        ("paper-omni-connectivity-xi2.0", 2.0),
    ] {
        let s = scenario(name);
        let c = s
            .connectivity
            .clone()
            .unwrap_or_else(|| panic!("{name}: no pairs"));
        assert_eq!((c.max_distance, c.pairs), (xi, vec![[1, 2], [2, 3]]));
        let m = arrives_without_violations(&s);
        let d = m.max_connectivity_distance.unwrap_or(f64::INFINITY);
        assert!(d <= xi, "{name}: a pair came {d} m apart");
    }
}

/// Without the constraint the chain of the ξ = 1.5 file comes apart: the enforced run is
/// not connected by accident.
#[test]
fn without_the_constraint_the_chain_comes_further_apart() {
    let mut s = scenario("paper-omni-connectivity-xi1.5");
    s.connectivity = None;
    let r = sim::run(&s, SimOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    let mut worst: f64 = 0.0;
    for k in r.records.iter().map(|t| t.k) {
        let at = |id: u32| {
            r.records
                .iter()
                .find(|t| t.k == k && t.robot == id)
                .map(|t| t.x)
                .unwrap_or_else(|| panic!("no record"))
        };
        for [a, b] in [[1, 2], [2, 3]] {
            let (p, q) = (at(a), at(b));
            worst = worst.max((p[0] - q[0]).hypot(p[1] - q[1]));
        }
    }
    assert!(worst > 1.7, "unconstrained pairs only {worst} m apart");
}

/// Over a lossy exchange (a fifth of the plans lost, the agents' neighbour rules, omni
/// stop points continued sideways) the collision scenario still arrives safely.
#[test]
fn omni_collision_scenario_arrives_over_a_lossy_exchange() {
    let s = scenario("paper-omni-collision");
    let opts = SimOptions {
        plan_loss: 0.2,
        ..SimOptions::default()
    };
    let r = sim::run(&s, opts).unwrap_or_else(|e| panic!("{e}"));
    let m = evaluate(&s, &r.records, &r.final_states);
    assert!(m.all_reached(), "not every robot arrived: {:?}", m.robots);
    let v = m.violations(&s);
    assert!(v.is_empty(), "violations: {v:?}");
}

/// Over a lossy exchange (a fifth of the plans lost) the connectivity pairs still stay
/// within ξ, on every seed tried: a robot solves its cones only against its partner's
/// plan of the previous tick, and holds its course when that plan is late
/// (`tubefleet_mpc::connectivity`). Solving against the late partner's older plan
/// instead let the ξ = 1.5 m chain come 1.515 m apart (seed 6).
#[test]
fn omni_connectivity_pairs_stay_within_xi_over_a_lossy_exchange() {
    for (name, xi) in [
        ("paper-omni-connectivity-xi1.5", 1.5),
        ("paper-omni-connectivity-xi2.0", 2.0),
    ] {
        for seed in [1, 2, 6, 7] {
            let mut s = scenario(name);
            s.seed = seed;
            let opts = SimOptions {
                plan_loss: 0.2,
                ..SimOptions::default()
            };
            let r = sim::run(&s, opts).unwrap_or_else(|e| panic!("{e}"));
            let m = evaluate(&s, &r.records, &r.final_states);
            assert!(
                m.all_reached(),
                "{name}, seed {seed}: not every robot arrived: {:?}",
                m.robots
            );
            let v = m.violations(&s);
            assert!(v.is_empty(), "{name}, seed {seed}: violations: {v:?}");
            let d = m.max_connectivity_distance.unwrap_or(f64::INFINITY);
            assert!(d <= xi, "{name}, seed {seed}: a pair came {d} m apart");
        }
    }
}
