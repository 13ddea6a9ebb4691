//! The `fleet` binary end to end: `fleet sim` writes the contract files into --out and
//! prints the Table I report; a bad scenario exits non-zero naming the key; `fleet
//! bench` prints both stages' quantiles.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::{parse_xml, read, scratch, thick_polylines, write, SMALL};

fn fleet(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn sim(scenario: &Path, out: &Path) -> Output {
    fleet(&[
        "sim",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

#[test]
fn sim_writes_trace_summary_and_plots() {
    let dir = scratch("cli-sim");
    let scenario = write(&dir, "small.toml", SMALL);
    let out = dir.join("out");
    let o = sim(&scenario, &out);
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));

    let trace = read(&out.join("trace.csv"));
    let mut lines = trace.lines();
    assert_eq!(
        lines.next(),
        Some("t,robot,x,y,theta,v,omega,stage1_ms,stage2_ms")
    );
    // 2 robots × 10 ticks, plus one final row per robot at t = duration.
    assert_eq!(lines.count(), 2 * 10 + 2);

    let j: serde_json::Value = serde_json::from_str(&read(&out.join("summary.json"))).unwrap();
    assert_eq!(j["scenario"], "small");
    assert_eq!(j["robots"].as_array().unwrap().len(), 2);
    for key in [
        "mean_travel_time",
        "min_pairwise_distance",
        "min_obstacle_clearance",
        "solve_time_ms",
        "fallback_ticks",
    ] {
        assert!(j["fleet"].get(key).is_some(), "fleet.{key} missing");
    }
    for key in ["travel_time", "cost", "reached"] {
        assert!(j["robots"][0].get(key).is_some(), "robots[0].{key} missing");
    }

    for (file, curves) in [
        ("trajectories.svg", 2),
        ("distances.svg", 1),
        ("solve_times.svg", 2),
    ] {
        let svg = read(&out.join(file));
        let names = parse_xml(&svg).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(names[0], "svg", "{file}");
        assert_eq!(thick_polylines(&svg), curves, "{file}");
    }

    let stdout = text(&o.stdout);
    assert!(
        stdout.contains("robot 7") && stdout.contains("robot 9"),
        "{stdout}"
    );
    assert!(!stdout.contains("paper"), "not a paper scenario:\n{stdout}");
    assert!(
        stdout.lines().any(|l| l.starts_with("VERDICT: ")),
        "{stdout}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sim_on_the_paper_scenario_prints_table_one() {
    let dir = scratch("cli-paper");
    let out = dir.join("out");
    let o = sim(Path::new("deploy/scenarios/paper-sim.toml"), &out);
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    let stdout = text(&o.stdout);
    for s in [
        "paper DI-DTMPC",
        "6.40",
        "7.60",
        "5.40",
        "6.20",
        "min pairwise distance",
    ] {
        assert!(stdout.contains(s), "{s} missing in\n{stdout}");
    }
    assert_eq!(read(&out.join("trace.csv")).lines().count(), 1 + 4 * 51);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_scenario_exits_non_zero_naming_the_key() {
    let dir = scratch("cli-bad");
    for (from, to, key) in [
        ("g_min = 0.25", "g_min = 0.0", "g_min"),
        ("radius = 0.1", "radius = -0.1", "obstacle[0].radius"),
        ("d_safe = 0.05", "d_safe = 0.05\nspeed = 2", "speed"),
        ("id = 9", "id = 7", "robot[1].id"),
        (
            "start = [0.2, 1.0, 0.0]",
            "start = [0.6, 1.62, 0.0]",
            "robot[1].start",
        ),
    ] {
        assert!(SMALL.contains(from));
        let scenario = write(&dir, "bad.toml", &SMALL.replacen(from, to, 1));
        let out = dir.join("out");
        let o = sim(&scenario, &out);
        assert!(!o.status.success(), "{to}: accepted");
        let err = text(&o.stderr);
        assert!(
            err.contains(key),
            "{to}: stderr {err:?} does not name {key}"
        );
        assert!(err.contains("bad.toml"), "{err}");
        assert!(!out.exists(), "{to}: outputs written for a bad scenario");
    }
    let o = fleet(&["sim", "/nonexistent/x.toml", "--out", "/tmp/never"]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("/nonexistent/x.toml"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn strict_sim_fails_when_robots_do_not_arrive() {
    let dir = scratch("cli-strict");
    // 0.4 s is too short to arrive.
    let scenario = write(
        &dir,
        "short.toml",
        &SMALL.replacen("duration = 2.0", "duration = 0.4", 1),
    );
    let out = dir.join("out");
    let p = scenario.to_str().unwrap();
    let o = fleet(&["sim", p, "--out", out.to_str().unwrap(), "--strict"]);
    assert_eq!(o.status.code(), Some(3), "stderr: {}", text(&o.stderr));
    assert!(text(&o.stdout).contains("VERDICT: FAIL"));
    let o = fleet(&["sim", p, "--out", out.to_str().unwrap()]);
    assert!(
        o.status.success(),
        "without --strict a finished run exits 0"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_prints_median_p99_max_of_both_stages() {
    let o = fleet(&["bench", "--ticks", "2", "--robots", "3"]);
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    let stdout = text(&o.stdout);
    assert!(stdout.contains("3 robots"), "{stdout}");
    assert!(stdout.contains("horizon N = 30"), "{stdout}");
    assert!(stdout.contains("6 samples per stage"), "{stdout}");
    for row in ["stage 1 ", "stage 2 ", "stage 1 + stage 2"] {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(row))
            .unwrap_or_else(|| panic!("no {row:?} row in\n{stdout}"));
        let nums: Vec<f64> = line[row.len()..]
            .split_whitespace()
            .filter_map(|w| w.parse().ok())
            .collect();
        assert_eq!(nums.len(), 3, "{line}");
        assert!(nums[0] <= nums[1] && nums[1] <= nums[2], "{line}");
    }
    let o = fleet(&["bench", "--ticks", "1", "--json"]);
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["robots"], 4);
    assert_eq!(j["solver"], "clarabel");
    assert!(j["solve_ms"]["total"]["median"].is_number());
    let o = fleet(&["bench", "--ticks", "2", "--solver", "ipm", "--json"]);
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["solver"], "ipm");
    assert_eq!(j["samples"], 8);
    let o = fleet(&["bench", "--ticks", "1", "--solver", "osqp"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("unknown QP solver \"osqp\""),
        "{}",
        text(&o.stderr)
    );
    let o = fleet(&["bench", "--ticks", "0"]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("ticks"));
}

/// `fleet sim --solver` replaces the scenario's `solver` key for the run (the summary's
/// configuration says which one ran) and refuses a name it does not know.
#[test]
fn sim_takes_the_qp_solver_from_the_command_line() {
    let dir = scratch("cli-sim-solver");
    let scenario = write(&dir, "small.toml", SMALL);
    let out = dir.join("out");
    let sim_with = |solver: &str| {
        fleet(&[
            "sim",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--solver",
            solver,
        ])
    };
    let o = sim_with("ipm");
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("ipm QP solver"),
        "{}",
        text(&o.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["config"]["solver"], "ipm");
    let o = sim_with("osqp");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("unknown QP solver \"osqp\""),
        "{}",
        text(&o.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Tables II and III: `fleet sim` on each case-study-2 file prints the paper's rows and
/// tubefleet's, labelled as such: this run (DI-DTMPC) and the same file under the
/// single-stage DMPC baseline, a cost per robot and a mean solve time each. In the DMPC
/// run every robot arrives with no violation and the connectivity pairs stay within ξ.
#[test]
fn sim_on_the_omni_files_prints_tables_two_and_three_with_the_dmpc_row() {
    for (name, title, robots, xi) in [
        (
            "paper-omni-connectivity-xi1.5",
            "Table II (connectivity, xi = 1.5 m)",
            3,
            Some(1.5),
        ),
        (
            "paper-omni-connectivity-xi2.0",
            "Table II (connectivity, xi = 2.0 m)",
            3,
            Some(2.0),
        ),
        ("paper-omni-collision", "Table III (collision)", 4, None),
    ] {
        let dir = scratch(&format!("cli-{name}"));
        let out = dir.join("out");
        let o = sim(Path::new(&format!("deploy/scenarios/{name}.toml")), &out);
        assert!(o.status.success(), "{name}: stderr: {}", text(&o.stderr));
        let stdout = text(&o.stdout);
        for s in [title, "PDMPC [9]", "DI-DTMPC, paper", "rows \"tubefleet\""] {
            assert!(stdout.contains(s), "{name}: {s} missing in\n{stdout}");
        }
        // tubefleet's rows: a finite, positive cost per robot, then the solve time.
        for method in ["DI-DTMPC", "DMPC"] {
            let row = stdout
                .lines()
                .find(|l| l.starts_with(&format!("{method}, tubefleet ")))
                .unwrap_or_else(|| panic!("{name}: no {method} row in\n{stdout}"));
            let cells: Vec<f64> = row
                .split_whitespace()
                .skip(2)
                .map(|c| c.parse().unwrap())
                .collect();
            assert_eq!(cells.len(), robots + 1, "{name}: {row}");
            assert!(cells.iter().all(|c| c.is_finite() && *c > 0.0), "{row}");
        }
        let dmpc = stdout
            .lines()
            .find(|l| l.starts_with("DMPC, tubefleet: "))
            .unwrap_or_else(|| panic!("{name}: no DMPC outcome in\n{stdout}"));
        assert!(
            dmpc.contains(&format!("{robots} of {robots} robots arrived"))
                && dmpc.ends_with("; no violation"),
            "{name}: {dmpc}"
        );
        if let Some(xi) = xi {
            let d: f64 = dmpc
                .split("max connected distance ")
                .nth(1)
                .and_then(|r| r.split(' ').next())
                .and_then(|d| d.parse().ok())
                .unwrap_or_else(|| panic!("{name}: no connected distance in {dmpc}"));
            assert!(d <= xi, "{name}: DMPC pair {d} m apart > xi {xi}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// `fleet table --save-failed DIR` writes each failed row as a scenario file that `fleet
/// sim` reads back as the row's scenario, `--solver` included. The base lasts 0.4 s, less
/// than the 1.4 s its robots need at top speed, so every row fails.
#[test]
fn table_saves_the_scenarios_of_failed_rows() {
    let dir = scratch("cli-table");
    let base = write(
        &dir,
        "short.toml",
        &SMALL.replacen("duration = 2.0", "duration = 0.4", 1),
    );
    let saved = dir.join("failed");
    let o = fleet(&[
        "table",
        base.to_str().unwrap(),
        "--seeds",
        "1",
        "--max-swap",
        "0",
        "--random",
        "0",
        "--save-failed",
        saved.to_str().unwrap(),
        "--solver",
        "ipm",
    ]);
    assert_eq!(o.status.code(), Some(3), "stderr: {}", text(&o.stderr));
    let stderr = text(&o.stderr);
    assert!(stderr.contains("(ipm QP solver)"), "{stderr}");
    let mut files: Vec<String> = std::fs::read_dir(&saved)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(files.len(), 2, "{files:?}");
    let seed_file = saved.join("small-seed-1.toml");
    assert!(
        files.contains(&"small-seed-1.toml".to_string()),
        "{files:?}"
    );
    assert!(
        stderr.contains(&format!("rerun: fleet sim {}", seed_file.display())),
        "{stderr}"
    );
    let s = tubefleet_agent::scenario::Scenario::from_file(&seed_file).unwrap();
    let mut expected = tubefleet_agent::scenario::Scenario::from_file(&base).unwrap();
    expected.seed = 1;
    expected.solver = tubefleet_agent::scenario::Backend::Ipm;
    assert_eq!(s, expected);
    // The ten-times-disturbance row: the bound and the longer run survive the round trip.
    let ten = files.iter().find(|f| f.contains("10x")).unwrap();
    let s = tubefleet_agent::scenario::Scenario::from_file(saved.join(ten)).unwrap();
    assert!(
        (s.disturbance[0] - 1e-2).abs() < 1e-12,
        "{:?}",
        s.disturbance
    );
    assert!((s.duration - 0.8).abs() < 1e-12, "{}", s.duration);
    let _ = std::fs::remove_dir_all(&dir);
}
