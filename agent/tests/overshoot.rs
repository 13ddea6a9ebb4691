//! A robot that has passed its goal and faces away from it must come back: the cost
//! alone makes it put the turn off for ever (turning away from the goal heading costs
//! heading error at once, the position gained is small), which stranded a robot 0.2 m
//! past its goal in a netns run. Lock step, the paper's scenario with that robot alone.

use tubefleet_agent::scenario::{RobotSpec, Scenario};
use tubefleet_agent::sim::{self, SimOptions};

#[test]
fn a_robot_past_its_goal_facing_away_turns_round_and_arrives() {
    let path = format!(
        "{}/../deploy/scenarios/paper-sim.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut s = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    s.robots = vec![RobotSpec {
        id: 1,
        start: [1.9995, 1.8366, 0.8367],
        goal: [1.80, 1.80, std::f64::consts::FRAC_PI_4],
    }];
    let r = sim::run(&s, SimOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    let (_, x) = r.final_states[0];
    let d = (x[0] - 1.80).hypot(x[1] - 1.80);
    assert!(
        d <= s.goal_tolerance,
        "ended {d:.3} m from the goal at {x:?} (goal tolerance {})",
        s.goal_tolerance
    );
}
