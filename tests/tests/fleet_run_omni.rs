//! `fleet run` of an omni fleet end to end (issue 12): the paper's case study 2 collision
//! file, four three-wheel robots crossing through the centre, as real `agent`, `gateway`
//! (`[wheels] kind = "omni3"`) and `loopback` processes over Zenoh on loopback. Checks on
//! what a user reads: the verdict's conditions in summary.json, the true states in
//! trace.csv, and the lateral velocities the agents commanded (its `vy` column).

use std::time::Duration;

use serde_json::Value;
use tubefleet_tests::{
    one_fleet_at_a_time, read_json, scenario_variant, scratch, start_fleet_run, wait_child,
};

/// One robot's rows of trace.csv: (theta, x, y, vy) per tick, the final row without vy.
struct Track {
    poses: Vec<[f64; 3]>,
    vy: Vec<f64>,
}

fn tracks(trace: &str, ids: &[u32]) -> Vec<(u32, Track)> {
    let mut lines = trace.lines();
    assert_eq!(
        lines.next(),
        Some("t,robot,x,y,theta,v,omega,stage1_ms,stage2_ms,vy"),
        "an omni run's trace ends with the vy column"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    ids.iter()
        .map(|id| {
            let mine: Vec<&Vec<&str>> = rows
                .iter()
                .filter(|r| r[1].parse::<u32>().ok() == Some(*id))
                .collect();
            let num = |s: &str| s.parse::<f64>().expect("number");
            let poses = mine
                .iter()
                .map(|r| [num(r[2]), num(r[3]), num(r[4])])
                .collect();
            let vy = mine
                .iter()
                .filter(|r| !r[9].is_empty())
                .map(|r| num(r[9]))
                .collect();
            (*id, Track { poses, vy })
        })
        .collect()
}

/// How far the robot moved along its own y axis [m]: each step's displacement of the
/// true position, projected on the body's left at the step's mid heading.
fn lateral_travel(poses: &[[f64; 3]]) -> f64 {
    poses
        .windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let dth = (b[2] - a[2] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            let mid = a[2] + dth / 2.0;
            -mid.sin() * (b[0] - a[0]) + mid.cos() * (b[1] - a[1])
        })
        .sum()
}

#[test]
fn the_omni_collision_scenario_arrives_over_zenoh_moving_sideways_without_a_violation() {
    let _g = one_fleet_at_a_time();
    let out = scratch("omni-run");
    let scenario = scenario_variant("paper-omni-collision.toml", &out, &[]);
    let child = start_fleet_run(&scenario, &out, None);
    let status = wait_child(child, Duration::from_secs(150));
    assert!(status.success(), "fleet run failed: {status:?}");

    // The verdict's conditions (VERDICT: OK): every robot arrived, no violation, in
    // continuous time (arcs rebuilt with the recorded [v, omega, vy]) and at the samples.
    let summary = read_json(&out.join("summary.json"));
    let robots = summary["robots"].as_array().expect("robots");
    assert_eq!(robots.len(), 4);
    for r in robots {
        assert_eq!(r["reached"], Value::Bool(true), "robot did not arrive: {r}");
    }
    let f = &summary["fleet"];
    assert_eq!(f["all_reached"], Value::Bool(true));
    assert_eq!(
        summary["violations"].as_array().map(Vec::len),
        Some(0),
        "{:#}",
        summary["violations"]
    );
    assert_eq!(f["safe"], Value::Bool(true));
    let g_min = summary["g_min"].as_f64().expect("g_min");
    for key in ["min_pairwise_distance", "min_pairwise_distance_samples"] {
        let d = f[key].as_f64().expect(key);
        assert!(d >= g_min, "{key} {d} m < g_min {g_min}");
    }
    // Every recorded input within U: the box and the wheel-speed rows, up to rounding
    // (a command on a wheel row is 1e-16 over it).
    let over = f["max_input_violation"].as_f64().expect("input violation");
    assert!(over <= 1e-9, "an input {over} outside U");
    eprintln!(
        "omni collision over zenoh: travel times {:?}, closest pair {} m",
        robots.iter().map(|r| &r["travel_time"]).collect::<Vec<_>>(),
        f["min_pairwise_distance"]
    );

    // Sideways motion, from the true states and from the commands. The robots start and
    // end at heading 0 and cross on the diagonals: an omni robot need not turn, so half
    // of each 2.4 m crossing is along its own y axis.
    let dt = summary["dt"].as_f64().expect("dt");
    let trace = std::fs::read_to_string(out.join("trace.csv")).expect("trace");
    let mut moved_sideways = 0;
    for (id, t) in tracks(&trace, &[1, 2, 3, 4]) {
        let seen = lateral_travel(&t.poses);
        let commanded: f64 = t.vy.iter().map(|vy| vy * dt).sum();
        let peak = t.vy.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        eprintln!(
            "robot {id}: {seen:+.3} m along its y axis (true states), {commanded:+.3} m commanded, peak |vy| {peak:.3} m/s"
        );
        // The recorded vy is what moved the robot: the commanded lateral travel matches
        // the true one to within the disturbance and the wheels' lag.
        assert!(
            (commanded - seen).abs() <= 0.05 + 0.1 * seen.abs(),
            "robot {id}: commanded {commanded:.3} m sideways, moved {seen:.3} m"
        );
        if seen.abs() >= 0.5 && peak >= 0.1 {
            moved_sideways += 1;
        }
    }
    assert!(
        moved_sideways >= 1,
        "no robot moved sideways: an omni fleet driven as unicycles"
    );
}
