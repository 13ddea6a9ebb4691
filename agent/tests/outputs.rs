//! The files `fleet sim` writes, checked on what a user reads from them: the trace's
//! header, rows and final samples; the summary's keys and its agreement with the trace;
//! well-formed SVG with one curve per robot (or pair); the Table I report.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use common::{parse_xml, read, scratch, thick_polylines, SMALL};
use tubefleet_agent::output::{self, FILES};
use tubefleet_agent::report;
use tubefleet_agent::scenario::Scenario;
use tubefleet_agent::sim::{self, SimOptions, SimResult};
use tubefleet_agent::trace;

fn small() -> Scenario {
    Scenario::from_toml_str(SMALL).unwrap()
}

fn paper(file: &str) -> Scenario {
    let p = format!("{}/../deploy/scenarios/{file}", env!("CARGO_MANIFEST_DIR"));
    Scenario::from_file(&p).unwrap_or_else(|e| panic!("{p}: {e}"))
}

fn simulate(s: &Scenario) -> SimResult {
    sim::run(s, SimOptions::default()).unwrap()
}

fn trace_text(res: &SimResult) -> String {
    let mut buf = Vec::new();
    trace::write_trace(res, &mut buf).unwrap();
    String::from_utf8(buf).unwrap()
}

#[test]
fn trace_has_the_contract_header_and_a_row_per_robot_tick_plus_finals() {
    let s = small();
    let res = simulate(&s);
    let text = trace_text(&res);
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t,robot,x,y,theta,v,omega,stage1_ms,stage2_ms")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let (n, ticks) = (s.robots.len(), s.ticks());
    assert_eq!(rows.len(), n * (ticks + 1));
    assert!(rows.iter().all(|r| r.len() == 9));
    // Tick rows: ordered by tick then robot, every field a number, t = k·dt.
    for (i, r) in rows[..n * ticks].iter().enumerate() {
        let t: f64 = r[0].parse().unwrap();
        assert!((t - (i / n) as f64 * s.dt).abs() < 1e-9, "row {i}: t = {t}");
        assert_eq!(r[1], s.robots[i % n].id.to_string());
        for f in &r[2..] {
            let v: f64 = f.parse().unwrap_or_else(|e| panic!("{f:?}: {e}"));
            assert!(v.is_finite());
        }
    }
    // Final rows at t = duration: the state after the last input, no input.
    for (r, (id, x)) in rows[n * ticks..].iter().zip(&res.final_states) {
        assert_eq!(r[0].parse::<f64>().unwrap(), s.duration);
        assert_eq!(r[1], id.to_string());
        for j in 0..3 {
            assert_eq!(r[2 + j].parse::<f64>().unwrap(), x[j]);
        }
        assert_eq!(&r[5..], ["", "", "", ""]);
    }
}

#[test]
fn trace_states_and_inputs_round_trip_exactly() {
    let res = simulate(&small());
    let text = trace_text(&res);
    for (line, rec) in text.lines().skip(1).zip(&res.records) {
        let f: Vec<f64> = line
            .split(',')
            .take(7)
            .map(|v| v.parse().unwrap())
            .collect();
        assert_eq!(&f[2..5], &rec.x[..]);
        assert_eq!(&f[5..7], &rec.u[..2]);
    }
}

#[test]
fn same_seed_same_trace_states() {
    let s = small();
    let strip = |t: String| -> Vec<String> {
        t.lines()
            .map(|l| l.split(',').take(7).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(
        strip(trace_text(&simulate(&s))),
        strip(trace_text(&simulate(&s)))
    );
}

#[test]
fn write_all_writes_every_file_and_a_summary_with_the_contract_keys() {
    let s = small();
    let res = simulate(&s);
    let dir = scratch("outputs");
    let w = output::write_all(&res, &dir).unwrap();
    assert_eq!(w.files.len(), FILES.len());
    for f in FILES {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let j: serde_json::Value = serde_json::from_str(&read(&dir.join("summary.json"))).unwrap();
    for key in [
        "scenario",
        "controller",
        "seed",
        "robots",
        "fleet",
        "violations",
        "fallbacks",
        "config",
    ] {
        assert!(j.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(j["scenario"], "small");
    assert_eq!(j["controller"], "di-dtmpc");
    assert_eq!(j["seed"], 3);
    let robots = j["robots"].as_array().unwrap();
    assert_eq!(robots.len(), 2);
    for (r, spec) in robots.iter().zip(&s.robots) {
        assert_eq!(r["id"], spec.id);
        for key in ["travel_time", "cost", "reached"] {
            assert!(r.get(key).is_some(), "robot lacks {key}");
        }
        // travel_time is null exactly when the robot did not arrive.
        assert_eq!(r["travel_time"].is_null(), r["reached"] == false);
    }
    let fleet = &j["fleet"];
    for key in [
        "mean_travel_time",
        "min_pairwise_distance",
        "min_obstacle_clearance",
        "fallback_ticks",
        "solve_time_ms",
        "all_reached",
        "safe",
    ] {
        assert!(fleet.get(key).is_some(), "fleet lacks {key}");
    }
    for stage in ["stage1", "stage2", "total"] {
        for q in ["median", "p99", "max"] {
            assert!(
                fleet["solve_time_ms"][stage][q].is_number(),
                "solve_time_ms.{stage}.{q}"
            );
        }
    }
    assert_eq!(
        fleet["safe"].as_bool().unwrap(),
        j["violations"].as_array().unwrap().is_empty()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn summary_distances_agree_with_the_trace() {
    let s = small();
    let res = simulate(&s);
    let (summary, _) = tubefleet_agent::summary::Summary::new(&res);
    // Recompute from trace rows alone: min distance between the two robots and to the
    // obstacle surface over every sample, finals included.
    let text = trace_text(&res);
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').take(4).map(|v| v.parse().unwrap()).collect())
        .collect();
    let mut min_pair = f64::INFINITY;
    for pair in rows.chunks(2) {
        min_pair = min_pair.min((pair[0][2] - pair[1][2]).hypot(pair[0][3] - pair[1][3]));
    }
    let o = s.obstacles[0];
    let min_obs = rows
        .iter()
        .map(|r| (r[2] - o.center[0]).hypot(r[3] - o.center[1]) - o.radius)
        .fold(f64::INFINITY, f64::min);
    let got_pair = summary.fleet.min_pairwise_distance_samples.unwrap();
    let got_obs = summary.fleet.min_obstacle_clearance_samples.unwrap();
    assert!(
        (got_pair - min_pair).abs() < 1e-12,
        "{got_pair} vs {min_pair}"
    );
    assert!((got_obs - min_obs).abs() < 1e-12, "{got_obs} vs {min_obs}");
    // Continuous time: never above the samples, and within what one period of motion
    // at top speed can take away from them.
    let step = s.v_bounds[1] * s.dt;
    let cont_pair = summary.fleet.min_pairwise_distance.unwrap();
    let cont_obs = summary.fleet.min_obstacle_clearance.unwrap();
    assert!(cont_pair <= got_pair && cont_pair >= got_pair - 2.0 * step);
    assert!(cont_obs <= got_obs && cont_obs >= got_obs - step);
    let closest = summary.fleet.closest_pair.unwrap();
    assert_eq!(closest.robots, [7, 9]);
    assert_eq!(closest.distance, cont_pair);
}

#[test]
fn plots_are_svg_with_one_curve_per_robot_and_per_pair() {
    let s = small();
    let res = simulate(&s);
    for (svg, curves) in [
        (tubefleet_agent::plots::trajectories_svg(&res).unwrap(), 2),
        (tubefleet_agent::plots::distances_svg(&res).unwrap(), 1),
        (tubefleet_agent::plots::solve_times_svg(&res).unwrap(), 2),
    ] {
        let names = parse_xml(&svg).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(names[0], "svg");
        assert!(names.iter().any(|n| n == "text"), "no labels");
        assert_eq!(thick_polylines(&svg), curves);
    }
    let traj = tubefleet_agent::plots::trajectories_svg(&res).unwrap();
    // One filled polygon per obstacle, axis labels present.
    assert_eq!(traj.matches("<polygon").count(), s.obstacles.len());
    assert!(traj.contains("x [m]") && traj.contains("y [m]"));
    assert!(traj.contains("robot 7") && traj.contains("robot 9"));
    let dist = tubefleet_agent::plots::distances_svg(&res).unwrap();
    assert!(dist.contains("g_min = 0.25 m"));
}

#[test]
fn many_robots_plot_at_most_ten_pairs_plus_the_minimum() {
    let s = tubefleet_agent::bench::bench_scenario(
        &small(),
        tubefleet_agent::bench::BenchOptions {
            ticks: Some(2),
            robots: Some(6),
        },
    )
    .unwrap();
    let res = simulate(&s);
    let svg = tubefleet_agent::plots::distances_svg(&res).unwrap();
    parse_xml(&svg).unwrap();
    // 15 pairs: the 10 closest plus the fleet minimum.
    assert_eq!(thick_polylines(&svg), 11);
    let traj = tubefleet_agent::plots::trajectories_svg(&res).unwrap();
    assert_eq!(thick_polylines(&traj), 6);
}

#[test]
fn table_one_shows_the_paper_column_only_for_paper_scenarios() {
    for (file, head, figures) in [
        (
            "paper-sim.toml",
            "paper DI-DTMPC",
            ["6.40", "7.60", "5.40", "6.20"],
        ),
        (
            "paper-sim-dmpc.toml",
            "paper DMPC",
            ["11.00", "8.60", "5.80", "9.00"],
        ),
    ] {
        let s = paper(file);
        let mut res = simulate(&Scenario {
            duration: 0.4,
            ..s.clone()
        });
        res.scenario = s;
        let (summary, m) = tubefleet_agent::summary::Summary::new(&res);
        let t = report::table(&summary, &m);
        assert!(t.contains(head), "{t}");
        for f in figures {
            assert!(t.contains(f), "{f} missing in\n{t}");
        }
        assert!(t.lines().last().unwrap().starts_with("VERDICT: "));
    }
    let res = simulate(&small());
    let (summary, m) = tubefleet_agent::summary::Summary::new(&res);
    let t = report::table(&summary, &m);
    assert!(!t.contains("paper"), "{t}");
    assert!(t.contains("robot 7") && t.contains("robot 9"));
}

#[test]
fn verdict_names_robots_that_did_not_arrive() {
    // 0.4 s is too short for anyone to arrive.
    let s = Scenario {
        duration: 0.4,
        ..small()
    };
    let (summary, _) = tubefleet_agent::summary::Summary::new(&simulate(&s));
    assert!(summary.robots.iter().all(|r| r.travel_time.is_none()));
    let v = report::verdict(&summary);
    assert!(v.starts_with("VERDICT: FAIL"), "{v}");
    assert!(
        v.contains("2 of 2 robots did not arrive (robot 7, 9)"),
        "{v}"
    );
}
