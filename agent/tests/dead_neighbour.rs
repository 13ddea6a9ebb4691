//! A neighbour that dies in a robot's way: two controllers in closed loop, their plans
//! exchanged as wire payloads through each one's `NeighbourTable`, as the networked
//! agents do. Robot 2 crosses robot 1's path; at tick `kill` its agent dies: its robot
//! keeps the last command for the gateway's timeout (plus latency), then stands still,
//! and its liveliness token goes. Robot 1 must keep g_min from robot 2's TRUE position
//! and still arrive.

use tubefleet_agent::neighbours::{NeighbourRules, NeighbourTable, TickNeighbour};
use tubefleet_agent::scenario::{RobotSpec, Scenario};
use tubefleet_mpc::model::{step, State};
use tubefleet_mpc::{Controller, Neighbour, TickStatus};
use tubefleet_proto::{encode, fleet_tag, PlanMsg};

const TIMEOUT: f64 = 0.5;
const LATENCY: f64 = 0.05;

/// deploy/scenarios/paper-sim.toml as it is.
fn paper_sim() -> Scenario {
    let path = format!(
        "{}/../deploy/scenarios/paper-sim.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    Scenario::from_file(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn scenario() -> Scenario {
    let mut s = paper_sim();
    s.obstacles.clear();
    s.robots = vec![
        RobotSpec {
            id: 1,
            start: [0.0, 1.0, 0.0],
            goal: [2.2, 1.0, 0.0],
        },
        RobotSpec {
            id: 2,
            start: [1.1, 0.0, std::f64::consts::FRAC_PI_2],
            goal: [1.1, 2.2, std::f64::consts::FRAC_PI_2],
        },
    ];
    s
}

struct Run {
    /// Closest true distance between two robots after the kill [m].
    min_after_kill: f64,
    /// Closest true distance over the whole run [m].
    min_distance: f64,
    /// Per robot, the tick at which it was within the goal tolerance, if it was (the
    /// dead robot's entry is whatever it is).
    arrived: Vec<Option<u64>>,
    /// Fallbacks of the live robots.
    fallbacks: usize,
}

fn run(kill: u64, last_plan_lost: bool, ticks: u64) -> Run {
    run_in(scenario(), kill, last_plan_lost, ticks)
}

/// The scenario's robots in closed loop; the second robot's agent dies at tick `kill`.
fn run_in(s: Scenario, kill: u64, last_plan_lost: bool, ticks: u64) -> Run {
    const DEAD: usize = 1;
    let n = s.robots.len();
    let cfg = s
        .controller_config()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let tag = fleet_tag(&s.name);
    let rules = NeighbourRules {
        horizon: s.horizon,
        dt: s.dt,
        v_max: s.v_bounds[1],
        stale_after: 5,
        stop_after: TIMEOUT + 0.1,
        gone_hold: 300,
        lateral: false,
    };
    let mut ctl: Vec<Controller> = s
        .robots
        .iter()
        .map(|r| Controller::new(&cfg, r.id, r.goal).unwrap_or_else(|e| panic!("{e}")))
        .collect();
    let mut tables: Vec<NeighbourTable> = s
        .robots
        .iter()
        .map(|r| NeighbourTable::new(tag, r.id, rules))
        .collect();
    let mut x: Vec<State> = s.robots.iter().map(|r| r.start).collect();
    // Each robot announces a stationary plan first, as the agent does.
    let mut wire: Vec<Vec<u8>> = x
        .iter()
        .zip(&s.robots)
        .map(|(xi, r)| {
            let p = tubefleet_mpc::Plan::stationary(0, *xi, s.horizon);
            encode(&PlanMsg::new(tag, r.id, 0, 0, 0, &p.states).expect("plan"))
        })
        .collect();
    for t in tables.iter_mut() {
        for r in &s.robots {
            t.on_presence(r.id, true, 0);
        }
    }
    let mut u_alive = [0.0; 3];
    let mut out = Run {
        min_after_kill: f64::INFINITY,
        min_distance: f64::INFINITY,
        arrived: vec![None; n],
        fallbacks: 0,
    };
    for k in 1..ticks {
        // Deliver last tick's plans (the dead robot's only while it lives).
        let dead = k > kill + 1 || (k == kill + 1 && last_plan_lost);
        for (i, t) in tables.iter_mut().enumerate() {
            for (j, bytes) in wire.iter().enumerate() {
                if i != j && !(j == DEAD && dead) {
                    t.on_plan(s.robots[j].id, bytes).expect("a good plan");
                }
            }
            if k == kill + 1 {
                t.on_presence(s.robots[DEAD].id, false, k);
            }
        }
        let mut u = vec![[0.0; 3]; n];
        for i in 0..n {
            if i == DEAD && k > kill {
                continue;
            }
            let held = tables[i].for_tick(k);
            let nbs: Vec<Neighbour<'_>> = held.iter().map(TickNeighbour::neighbour).collect();
            let o = ctl[i].step(k, &x[i], &nbs);
            if matches!(o.status, TickStatus::Fallback(_)) {
                out.fallbacks += 1;
            }
            u[i] = o.u;
            wire[i] =
                encode(&PlanMsg::new(tag, s.robots[i].id, k, 0, 0, &o.plan.states).expect("plan"));
        }
        // The dead robot's body: the gateway keeps the last command (of tick `kill`)
        // until its timeout, counted from the command's arrival, then commands zero.
        // 10 ms sub-steps, so that the stop lands inside the period.
        if k <= kill {
            u_alive = u[DEAD];
        }
        let stop_at = kill as f64 * s.dt + LATENCY + TIMEOUT;
        for i in 0..n {
            for sub in 0..20 {
                let t = k as f64 * s.dt + sub as f64 * 0.01;
                let ui = match (i == DEAD, k > kill) {
                    (true, true) if t < stop_at => u_alive,
                    (true, true) => [0.0; 3],
                    _ => u[i],
                };
                x[i] = step(&x[i], &ui, 0.01, s.integrator);
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                let d = (x[i][0] - x[j][0]).hypot(x[i][1] - x[j][1]);
                out.min_distance = out.min_distance.min(d);
                if k > kill {
                    out.min_after_kill = out.min_after_kill.min(d);
                }
            }
            let g = s.robots[i].goal;
            if out.arrived[i].is_none()
                && (x[i][0] - g[0]).hypot(x[i][1] - g[1]) <= s.goal_tolerance
            {
                out.arrived[i] = Some(k);
            }
        }
    }
    out
}

#[test]
fn a_robot_keeps_clear_of_a_neighbour_that_dies_in_its_way_and_still_arrives() {
    let g_min = scenario().g_min;
    let mut report = Vec::new();
    let mut bad = Vec::new();
    let kills: Vec<u64> = std::env::var("KILL")
        .ok()
        .and_then(|v| v.parse().ok())
        .map_or((3..=12).collect(), |k| vec![k]);
    for kill in kills {
        for lost in [false, true] {
            let r = run(kill, lost, 100);
            let line = format!(
            "kill at {kill} (last plan lost: {lost}): closest {:.3} m (after the kill {:.3} m), robot 1 arrived at {:?}, {} fallbacks",
            r.min_distance, r.min_after_kill, r.arrived[0], r.fallbacks
        );
            if r.min_distance < g_min || r.arrived[0].is_none() {
                bad.push(line.clone());
            }
            report.push(line);
        }
    }
    println!("{}", report.join("\n"));
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// The paper's fleet (its obstacles, four robots crossing at the centre) with robot
/// 2's agent killed on its way: the others must keep g_min from it and still arrive,
/// though it may stop in their way for good (a silent robot stands for good and ranks
/// first in the yielding order, so a robot that waits beside it backs off: the
/// `tubefleet_mpc` liveness docs). As `fleet_run`'s killed-agent test, in lock step.
#[test]
fn the_paper_fleet_gets_round_a_robot_whose_agent_dies_on_its_way() {
    let s = paper_sim();
    let mut report = Vec::new();
    let mut bad = Vec::new();
    let kills: Vec<u64> = std::env::var("KILL")
        .ok()
        .and_then(|v| v.parse().ok())
        .map_or((2..=14).step_by(2).collect(), |k| vec![k]);
    for kill in kills {
        let r = run_in(s.clone(), kill, false, 150);
        let line = format!(
            "kill at {kill}: closest {:.3} m, arrived {:?}, {} fallbacks",
            r.min_distance, r.arrived, r.fallbacks
        );
        let lost = (0..s.robots.len()).any(|i| i != 1 && r.arrived[i].is_none());
        if r.min_distance < s.g_min || lost {
            bad.push(line.clone());
        }
        report.push(line);
    }
    println!("{}", report.join("\n"));
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn a_robot_that_finds_itself_inside_its_obstacle_margin_gets_out_without_falling_back() {
    use tubefleet_agent::scenario::Obstacle;
    let mut s = scenario();
    s.obstacles = vec![Obstacle {
        center: [1.0, 1.0],
        radius: 0.1,
    }];
    // Clearance 30 mm: inside d_safe + r_p (a late command on a loaded machine).
    s.robots = vec![RobotSpec {
        id: 1,
        start: [1.0, 1.0 - 0.1 - 0.03, 0.0],
        goal: [1.8, 1.5, 0.0],
    }];
    // As the networked agent: its real-time margin may be eaten, no more.
    let cfg = s
        .controller_config()
        .relaxable(Some(0.05))
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut c =
        Controller::new(&cfg, s.robots[0].id, s.robots[0].goal).unwrap_or_else(|e| panic!("{e}"));
    let mut x = s.robots[0].start;
    let clearance = |x: &State| (x[0] - 1.0).hypot(x[1] - 1.0) - 0.1;
    let start = clearance(&x);
    let mut worst = start;
    let mut fallbacks = Vec::new();
    let mut arrived = None;
    for k in 0..60 {
        let o = c.step(k, &x, &[]);
        if let TickStatus::Fallback(r) = o.status {
            fallbacks.push((k, r));
        }
        x = step(&x, &o.u, s.dt, s.integrator);
        worst = worst.min(clearance(&x));
        let g = s.robots[0].goal;
        if arrived.is_none() && (x[0] - g[0]).hypot(x[1] - g[1]) <= s.goal_tolerance {
            arrived = Some(k);
        }
    }
    assert!(fallbacks.is_empty(), "fell back: {fallbacks:?}");
    // Not nearer than by the tube radius, the bound on the true state's distance from
    // the nominal that the relaxed rows hold.
    let r_p = c.tube().r_p;
    assert!(
        worst >= start - r_p,
        "came nearer: clearance {worst:.4} m from {start:.4} m (r_p {r_p:.4} m)"
    );
    assert!(arrived.is_some(), "did not arrive: {x:?}");
}
