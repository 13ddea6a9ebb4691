//! Unit tests of [`super`] (the scenario file): kept apart so that `scenario.rs` reads as
//! the format and its checks alone.

use super::*;

#[test]
fn paper_scenarios_parse() {
    for (f, ticks) in [("paper-sim.toml", 50), ("paper-sim-dmpc.toml", 100)] {
        let p = format!("{}/../deploy/scenarios/{f}", env!("CARGO_MANIFEST_DIR"));
        let s = Scenario::from_file(&p).unwrap_or_else(|e| panic!("{p}: {e}"));
        assert_eq!(s.robots.len(), 4);
        assert_eq!(s.ticks(), ticks);
    }
}

/// The paper's values, Section IV-A of `shared/paper/di-dtmpc.txt`.
#[test]
fn paper_scenarios_match_section_iv_a() {
    use std::f64::consts::PI;
    for (f, kind, duration) in [
        ("paper-sim.toml", ControllerKind::DiDtmpc, 10.0),
        // Longer than the paper's 10 s, so that its 11.0 s (Table I) can appear.
        ("paper-sim-dmpc.toml", ControllerKind::Dmpc, 20.0),
    ] {
        let p = format!("{}/../deploy/scenarios/{f}", env!("CARGO_MANIFEST_DIR"));
        let s = Scenario::from_file(&p).unwrap_or_else(|e| panic!("{p}: {e}"));
        assert_eq!(s.controller, kind);
        assert_eq!((s.dt, s.horizon, s.duration), (0.2, 30, duration));
        assert_eq!(s.workspace, [[-0.5, -0.5], [2.5, 2.5]]);
        assert_eq!(s.v_bounds, [0.0, 0.5]);
        assert!((s.omega_bounds[0] + 2.0 * PI).abs() < 1e-8);
        assert!((s.omega_bounds[1] - 2.0 * PI).abs() < 1e-8);
        assert_eq!((s.q, s.r), ([1.0, 5.0, 0.5], [0.5, 0.05]));
        assert_eq!(s.disturbance, [1e-3, 1e-3, 5e-4]);
        assert_eq!((s.g_min, s.d_safe, s.delta), (0.25, 0.05, 0.06));
        assert_eq!(s.consistency, [0.35, 0.35, 0.6]);
        assert_eq!(
            (s.r_comm, s.terminal_shrink, s.terminal_min),
            (1.0, 0.97, 1e-8)
        );
        let obstacles: Vec<_> = s.obstacles.iter().map(|o| (o.center, o.radius)).collect();
        assert_eq!(
            obstacles,
            [([0.9, 0.9], 0.10), ([0.45, 1.35], 0.08), ([1.5, 0.5], 0.08)]
        );
        let q = PI / 4.0;
        let want = [
            (1, [0.2, 0.2, q], [1.8, 1.8, q]),
            (2, [1.8, 0.2, 3.0 * q], [0.4, 1.8, 3.0 * q]),
            (3, [0.2, 1.8, -q], [1.6, 0.2, -q]),
            (4, [1.8, 1.4, -3.0 * q], [0.4, 0.55, -3.0 * q]),
        ];
        for (r, (id, start, goal)) in s.robots.iter().zip(want) {
            assert_eq!(r.id, id);
            for j in 0..3 {
                assert!((r.start[j] - start[j]).abs() < 1e-9, "{f} robot {id} start");
                assert!((r.goal[j] - goal[j]).abs() < 1e-9, "{f} robot {id} goal");
            }
        }
    }
}

/// A small valid scenario; tests break one thing at a time.
const BASE: &str = r#"
name = "base"
dt = 0.2
horizon = 10
duration = 2.0
workspace = [[0.0, 0.0], [2.0, 2.0]]
v_bounds = [0.0, 0.5]
omega_bounds = [-1.0, 1.0]
q = [1.0, 5.0, 0.5]
r = [0.5, 0.05]
g_min = 0.25
d_safe = 0.05

[[obstacle]]
center = [1.0, 1.0]
radius = 0.1

[[robot]]
id = 1
start = [0.2, 0.2, 0.0]
goal = [1.8, 0.2, 0.0]

[[robot]]
id = 2
start = [0.2, 1.8, 0.0]
goal = [1.8, 1.8, 0.0]
"#;

fn with(from: &str, to: &str) -> String {
    assert!(BASE.contains(from), "{from:?} not in BASE");
    BASE.replacen(from, to, 1)
}

fn invalid_key(text: &str) -> String {
    match Scenario::from_toml_str(text) {
        Err(ScenarioError::Invalid { key, message }) => {
            let shown = Scenario::from_toml_str(text)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(shown.contains(&key), "{shown:?} does not name {key:?}");
            assert!(!message.is_empty());
            key
        }
        other => panic!("expected Invalid, got {other:?} for\n{text}"),
    }
}

fn parse_error(text: &str) -> String {
    match Scenario::from_toml_str(text) {
        Err(e @ ScenarioError::Parse(_)) => e.to_string(),
        other => panic!("expected Parse, got {other:?} for\n{text}"),
    }
}

#[test]
fn base_and_defaults() {
    let s = Scenario::from_toml_str(BASE).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.controller, ControllerKind::DiDtmpc);
    assert_eq!(s.integrator, Integrator::Rk4);
    assert_eq!(s.seed, 1);
    assert_eq!(s.disturbance, [0.0; 3]);
    assert_eq!((s.delta, s.r_comm, s.goal_tolerance), (0.06, 1.0, 0.05));
    assert_eq!((s.terminal_shrink, s.terminal_min), (0.97, 1e-8));
    assert_eq!(s.consistency, [0.35, 0.35, 0.6]);
    assert_eq!(s.ticks(), 10);
    assert_eq!((s.solve_budget, s.solve_budget()), (None, 0.1));
    assert_eq!(s.solver, tubefleet_mpc::Backend::Clarabel);
}

#[test]
fn the_qp_solver_is_chosen_by_name_and_a_wrong_one_is_named() {
    let s = Scenario::from_toml_str(&with("dt = 0.2", "dt = 0.2\nsolver = \"ipm\""))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.solver, tubefleet_mpc::Backend::Ipm);
    let cfg = s
        .controller_config()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(cfg.solver(), tubefleet_mpc::Backend::Ipm);
    let e = parse_error(&with("dt = 0.2", "dt = 0.2\nsolver = \"osqp\""));
    assert!(e.contains("osqp") && e.contains("clarabel"), "{e}");
}

#[test]
fn the_solve_budget_is_optional_and_stays_out_of_the_config_when_absent() {
    let s = Scenario::from_toml_str(BASE).unwrap_or_else(|e| panic!("{e}"));
    let json = serde_json::to_string(&s).unwrap_or_else(|e| panic!("{e}"));
    assert!(!json.contains("solve_budget"), "{json}");
    let s = Scenario::from_toml_str(&with("dt = 0.2", "dt = 0.2\nsolve_budget = 0.05"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((s.solve_budget, s.solve_budget()), (Some(0.05), 0.05));
    let json = serde_json::to_string(&s).unwrap_or_else(|e| panic!("{e}"));
    assert!(json.contains("\"solve_budget\":0.05"), "{json}");
    let e = parse_error(&with("dt = 0.2", "dt = 0.2\nsolve_budget = \"fast\""));
    assert!(e.contains("solve_budget"), "{e}");
}

#[test]
fn unknown_keys_are_rejected_and_named() {
    for (text, key) in [
        (with("dt = 0.2", "dt = 0.2\nhorizn = 3"), "horizn"),
        (
            with("radius = 0.1", "radius = 0.1\nradious = 0.2"),
            "radious",
        ),
        (with("id = 2", "id = 2\nspeed = 1.0"), "speed"),
    ] {
        let e = parse_error(&text);
        assert!(e.contains(key), "{e:?} does not name {key:?}");
    }
}

#[test]
fn missing_and_mistyped_keys_are_named() {
    let e = parse_error(&with("g_min = 0.25\n", ""));
    assert!(e.contains("g_min"), "{e}");
    let e = parse_error(&with("dt = 0.2", "dt = \"fast\""));
    assert!(e.contains("dt"), "{e}");
    let e = parse_error(&with(
        "name = \"base\"",
        "name = \"base\"\ncontroller = \"pid\"",
    ));
    assert!(e.contains("controller"), "{e}");
    let e = parse_error(&with("id = 2", "id = -2"));
    assert!(e.contains("id"), "{e}");
}

#[test]
fn impossible_values_name_their_key() {
    let cases: &[(&str, &str, &str)] = &[
        ("radius = 0.1", "radius = -0.1", "obstacle[0].radius"),
        ("radius = 0.1", "radius = 0.0", "obstacle[0].radius"),
        ("g_min = 0.25", "g_min = 0.0", "g_min"),
        ("g_min = 0.25", "g_min = -0.3", "g_min"),
        ("g_min = 0.25", "g_min = nan", "g_min"),
        ("d_safe = 0.05", "d_safe = -0.01", "d_safe"),
        ("dt = 0.2", "dt = 0.0", "dt"),
        ("dt = 0.2", "dt = inf", "dt"),
        ("horizon = 10", "horizon = 1", "horizon"),
        ("duration = 2.0", "duration = 0.1", "duration"),
        ("duration = 2.0", "duration = 1e9", "duration"),
        ("duration = 2.0", "duration = 2.1", "duration"),
        ("[2.0, 2.0]]", "[0.0, 2.0]]", "workspace"),
        ("v_bounds = [0.0, 0.5]", "v_bounds = [0.1, 0.5]", "v_bounds"),
        ("v_bounds = [0.0, 0.5]", "v_bounds = [0.0, 0.0]", "v_bounds"),
        (
            "omega_bounds = [-1.0, 1.0]",
            "omega_bounds = [1.0, -1.0]",
            "omega_bounds",
        ),
        ("q = [1.0, 5.0, 0.5]", "q = [-1.0, 5.0, 0.5]", "q"),
        ("r = [0.5, 0.05]", "r = [0.5, 0.0]", "r"),
        (
            "g_min = 0.25",
            "g_min = 0.25\ndisturbance = [1e-3, -1e-3, 0.0]",
            "disturbance",
        ),
        ("g_min = 0.25", "g_min = 0.25\ndelta = -0.1", "delta"),
        (
            "g_min = 0.25",
            "g_min = 0.25\nconsistency = [0.3, 0.0, 0.6]",
            "consistency",
        ),
        ("g_min = 0.25", "g_min = 0.25\nr_comm = 0.2", "r_comm"),
        (
            "g_min = 0.25",
            "g_min = 0.25\nterminal_shrink = 1.5",
            "terminal_shrink",
        ),
        (
            "g_min = 0.25",
            "g_min = 0.25\nterminal_min = 0.0",
            "terminal_min",
        ),
        (
            "g_min = 0.25",
            "g_min = 0.25\ngoal_tolerance = 0.0",
            "goal_tolerance",
        ),
        ("dt = 0.2", "dt = 0.2\nsolve_budget = 0.0", "solve_budget"),
        ("dt = 0.2", "dt = 0.2\nsolve_budget = -0.05", "solve_budget"),
        // The budget must fit in one period.
        ("dt = 0.2", "dt = 0.2\nsolve_budget = 0.2", "solve_budget"),
        ("dt = 0.2", "dt = 0.2\nsolve_budget = 1.5", "solve_budget"),
        ("dt = 0.2", "dt = 0.2\nsolve_budget = nan", "solve_budget"),
        ("dt = 0.2", "dt = 0.2\nsolve_budget = inf", "solve_budget"),
        ("name = \"base\"", "name = \"\"", "name"),
        ("name = \"base\"", "name = \"my fleet\"", "name"),
        (
            "center = [1.0, 1.0]",
            "center = [1.0, nan]",
            "obstacle[0].center",
        ),
        // Start or goal inside an obstacle or its d_safe margin.
        (
            "start = [0.2, 1.8, 0.0]",
            "start = [1.0, 1.12, 0.0]",
            "robot[1].start",
        ),
        (
            "goal = [1.8, 0.2, 0.0]",
            "goal = [0.95, 0.95, 0.0]",
            "robot[0].goal",
        ),
        // Outside the workspace.
        (
            "start = [0.2, 0.2, 0.0]",
            "start = [-0.2, 0.2, 0.0]",
            "robot[0].start",
        ),
        (
            "goal = [1.8, 1.8, 0.0]",
            "goal = [1.8, 2.5, 0.0]",
            "robot[1].goal",
        ),
        (
            "start = [0.2, 0.2, 0.0]",
            "start = [0.2, 0.2, inf]",
            "robot[0].start",
        ),
        // Two robots closer than g_min.
        (
            "start = [0.2, 1.8, 0.0]",
            "start = [0.3, 0.3, 0.0]",
            "robot[1].start",
        ),
        (
            "goal = [1.8, 1.8, 0.0]",
            "goal = [1.8, 0.3, 0.0]",
            "robot[1].goal",
        ),
        // Duplicate ids.
        ("id = 2", "id = 1", "robot[1].id"),
        // The omni3 keys: required by omni3, refused elsewhere, positive.
        (
            "g_min = 0.25",
            "g_min = 0.25\nwheel_radius = 0.03",
            "wheel_radius",
        ),
        (
            "name = \"base\"",
            "name = \"base\"\nmodel = \"omni3\"",
            "wheel_radius",
        ),
        (
            "name = \"base\"",
            "name = \"base\"\nmodel = \"omni3\"\nwheel_radius = 0.03\nbase_radius = 0.1",
            "wheel_speed_max",
        ),
        (
            "name = \"base\"",
            "name = \"base\"\nmodel = \"omni3\"\nwheel_radius = 0.03\nbase_radius = -0.1\nwheel_speed_max = 20.0",
            "base_radius",
        ),
        // Connectivity pairs: robots of the fleet, within max_distance at both ends.
        (
            "g_min = 0.25",
            "g_min = 0.25\nconnectivity = { max_distance = 1.9, pairs = [[1, 3]] }",
            "connectivity.pairs[0]",
        ),
        (
            "g_min = 0.25",
            "g_min = 0.25\nconnectivity = { max_distance = 1.5, pairs = [[1, 2]] }",
            "connectivity.pairs[0]",
        ),
        (
            "g_min = 0.25",
            "g_min = 0.25\nconnectivity = { max_distance = 0.2, pairs = [[1, 2]] }",
            "connectivity.max_distance",
        ),
        (
            "g_min = 0.25",
            "g_min = 0.25\nconnectivity = { max_distance = 1.9, pairs = [] }",
            "connectivity.pairs",
        ),
        // omni3 drives backwards and sideways: v_min < 0.
        (
            "name = \"base\"",
            "name = \"base\"\nmodel = \"omni3\"\nwheel_radius = 0.03\nbase_radius = 0.1\nwheel_speed_max = 20.0",
            "v_bounds",
        ),
    ];
    for &(from, to, key) in cases {
        assert_eq!(invalid_key(&with(from, to)), key, "{from} -> {to}");
    }
}

#[test]
fn model_defaults_to_the_unicycle_and_omni3_parses() {
    let s = Scenario::from_toml_str(BASE).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.model, ModelName::Unicycle);
    assert_eq!(s.robot_model(), RobotModel::Unicycle);
    let text = with(
        "name = \"base\"",
        "name = \"base\"\nmodel = \"omni3\"\nwheel_radius = 0.03\nbase_radius = 0.15\nwheel_speed_max = 20.0",
    )
    .replace("v_bounds = [0.0, 0.5]", "v_bounds = [-0.5, 0.5]");
    let s = Scenario::from_toml_str(&text).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        s.robot_model(),
        RobotModel::Omni3(Omni3 {
            wheel_radius: 0.03,
            base_radius: 0.15,
            wheel_speed_max: 20.0
        })
    );
    let e = parse_error(&with(
        "name = \"base\"",
        "name = \"base\"\nmodel = \"tank\"",
    ));
    assert!(e.contains("model"), "{e}");
}

#[test]
fn an_empty_fleet_is_an_error_naming_robot() {
    let i = BASE.find("[[robot]]").unwrap_or(BASE.len());
    assert_eq!(invalid_key(&BASE[..i]), "robot");
}

#[test]
fn every_shipped_scenario_is_valid() {
    let dir = format!("{}/../deploy/scenarios", env!("CARGO_MANIFEST_DIR"));
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{dir}: {e}")) {
        let p = entry.unwrap_or_else(|e| panic!("{dir}: {e}")).path();
        if p.extension().is_some_and(|e| e == "toml") {
            let s = Scenario::from_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            // The file is named after the scenario.
            assert_eq!(
                p.file_stem().and_then(|f| f.to_str()),
                Some(s.name.as_str())
            );
            n += 1;
        }
    }
    assert!(n >= 2);
}

#[test]
fn the_documented_example_parses() {
    let p = format!(
        "{}/../deploy/scenarios/README.md",
        env!("CARGO_MANIFEST_DIR")
    );
    let doc = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{p}: {e}"));
    let start = doc.find("```toml\n").map(|i| i + 8);
    let block = start.and_then(|i| doc[i..].find("```").map(|j| &doc[i..i + j]));
    let block = block.unwrap_or_else(|| panic!("no toml block in {p}"));
    let s = Scenario::from_toml_str(block).unwrap_or_else(|e| panic!("{p}: {e}"));
    assert_eq!(
        (s.name.as_str(), s.robots.len(), s.ticks()),
        ("two-robots", 2, 50)
    );
}

#[test]
fn files_that_cannot_be_read_name_the_path() {
    let e = Scenario::from_file("/nonexistent/fleet.toml").err();
    let e = e.map(|e| e.to_string()).unwrap_or_default();
    assert!(e.contains("/nonexistent/fleet.toml"), "{e}");
}
