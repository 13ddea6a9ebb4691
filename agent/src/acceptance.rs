//! The controller's acceptance table behind `fleet table`: lock-step runs of the
//! scenario families the controller is judged on, one row each, with arrival, safety in
//! continuous time and at the samples, travel time and the share of held ticks.
//!
//! Families (all from one base scenario, normally `deploy/scenarios/paper-sim.toml`):
//! - `paper-sim` with disturbance seeds 1..=`seeds`;
//! - antipodal swaps of 4, 8, 16 and 32 robots ([`crate::bench::antipodal_fleet`],
//!   the base's obstacles where they leave starts and goals free), lossless and with a
//!   fifth of the plans lost (the agents' neighbour rules, `SimOptions::plan_loss`);
//! - random fleets of 6–12 robots among random obstacles ([`random_fleet`]);
//! - `paper-sim` with ten times its disturbance bound, arrival judged within twice the
//!   controller's settle radius (`Controller::settle_radius`: what its tube can honour).
//!
//! A row passes when every robot arrives within the run's duration and no safety check
//! fails in continuous time ([`crate::metrics::Metrics::violations`]). The held-tick
//! share is the robot-ticks that held their course because a neighbour's plan was late
//! (`FallbackReason::NeighbourLate`) over all robot-ticks.
//!
//! This module measures; it never judges speed.

use tubefleet_mpc::{FallbackReason, TickStatus};

use crate::bench::antipodal_fleet;
use crate::disturbance::Disturbance;
use crate::metrics::{evaluate, Metrics};
use crate::scenario::{Obstacle, RobotSpec, Scenario, ScenarioError};
use crate::sim::{self, SimOptions, SimResult};

/// What to run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableOptions {
    /// paper-sim disturbance seeds 1..=seeds.
    pub seeds: u64,
    /// Largest antipodal swap (4, 8, 16, 32: those ≤ this).
    pub max_swap: usize,
    /// Random fleets (seeds 1..=random).
    pub random: u64,
    /// Plan loss of the lossy swap rows.
    pub loss: f64,
    /// Threads that solve the robots of a tick (`SimOptions::threads`; `None`: all
    /// cores). The rows are the same for any count.
    pub threads: Option<std::num::NonZeroUsize>,
}

impl Default for TableOptions {
    fn default() -> Self {
        Self {
            seeds: 100,
            max_swap: 32,
            random: 10,
            loss: 0.2,
            threads: None,
        }
    }
}

/// One row of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Family and case, e.g. `swap-8 loss 0.2`.
    pub case: String,
    /// Robots in the run.
    pub robots: usize,
    /// Every robot arrived.
    pub arrived: bool,
    /// Robots that arrived.
    pub arrived_count: usize,
    /// Violations in continuous time (empty: safe).
    pub violations: Vec<String>,
    /// Violations at the samples only.
    pub sample_violations: Vec<String>,
    /// Mean travel time \[s\] (when every robot arrived).
    pub mean_travel: Option<f64>,
    /// Mean straight-line time ‖goal − start‖ / v_max \[s\].
    pub straight_line: f64,
    /// Share of robot-ticks held for a late neighbour.
    pub held: f64,
    /// Share of robot-ticks that fell back for any reason.
    pub fallback: f64,
    /// Continuous-time minimum separation \[m\].
    pub min_distance: f64,
    /// Continuous-time minimum obstacle clearance \[m\].
    pub min_clearance: f64,
    /// The row's scenario, as run (`fleet sim` reruns it from [`Row::scenario_toml`]).
    pub scenario: Scenario,
    /// The row's plan loss (`fleet sim --plan-loss`).
    pub plan_loss: f64,
}

impl Row {
    /// Every robot arrived and nothing was violated.
    pub fn passed(&self) -> bool {
        self.arrived && self.violations.is_empty()
    }

    /// The row's scenario as a scenario file, for `fleet sim` to rerun the row with its
    /// plots (add `--plan-loss` [`Row::plan_loss`] when it is not 0).
    ///
    /// # Errors
    /// The TOML serializer's, which a valid scenario never gives.
    pub fn scenario_toml(&self) -> Result<String, toml::ser::Error> {
        Ok(format!(
            "# fleet table row \"{}\"{}\n{}",
            self.case,
            if self.plan_loss > 0.0 {
                format!(" (rerun with fleet sim --plan-loss {})", self.plan_loss)
            } else {
                String::new()
            },
            toml::to_string(&self.scenario)?
        ))
    }

    fn of(case: String, s: &Scenario, loss: f64, res: &SimResult, m: &Metrics) -> Self {
        let n = res.records.len().max(1) as f64;
        let count = |f: &dyn Fn(&TickStatus) -> bool| {
            res.records.iter().filter(|r| f(&r.status)).count() as f64 / n
        };
        let v_max = s.v_bounds[1].max(1e-9);
        let straight = s
            .robots
            .iter()
            .map(|r| (r.goal[0] - r.start[0]).hypot(r.goal[1] - r.start[1]) / v_max)
            .sum::<f64>()
            / s.robots.len().max(1) as f64;
        Self {
            case,
            robots: s.robots.len(),
            arrived: m.all_reached(),
            arrived_count: m.robots.iter().filter(|r| r.reached).count(),
            violations: m.violations(s),
            sample_violations: m.violations_at_samples(s),
            mean_travel: m.mean_travel_time,
            straight_line: straight,
            held: count(&|t| matches!(t, TickStatus::Fallback(FallbackReason::NeighbourLate))),
            fallback: count(&|t| matches!(t, TickStatus::Fallback(_))),
            min_distance: m.min_pairwise_distance,
            min_clearance: m.min_obstacle_clearance,
            scenario: s.clone(),
            plan_loss: loss,
        }
    }
}

/// Why the table could not be built.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// A derived scenario is unusable.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A controller could not be built.
    #[error(transparent)]
    Config(#[from] tubefleet_mpc::ConfigError),
}

/// Runs one case, the robots of a tick on `threads` threads (`None`: all cores).
///
/// # Errors
/// [`TableError`] when the controller cannot be built.
pub fn run_case(
    case: String,
    s: &Scenario,
    loss: f64,
    threads: Option<std::num::NonZeroUsize>,
) -> Result<Row, TableError> {
    let opts = SimOptions {
        warm_start_every: 0,
        plan_loss: loss,
        threads,
        ..SimOptions::default()
    };
    let res = sim::run(s, opts)?;
    let m = evaluate(s, &res.records, &res.final_states);
    Ok(Row::of(case, s, loss, &res, &m))
}

/// Every case of the table for `base`, in order; `progress` sees each row as it is done.
///
/// # Errors
/// [`TableError`] when a derived scenario or a controller cannot be built.
pub fn table(
    base: &Scenario,
    opts: TableOptions,
    mut progress: impl FnMut(&Row),
) -> Result<Vec<Row>, TableError> {
    let mut rows = Vec::new();
    let mut push = |r: Row, rows: &mut Vec<Row>| {
        progress(&r);
        rows.push(r);
    };
    for seed in 1..=opts.seeds {
        let s = Scenario {
            seed,
            ..base.clone()
        };
        push(
            run_case(format!("{} seed {seed}", base.name), &s, 0.0, opts.threads)?,
            &mut rows,
        );
    }
    for n in [4usize, 8, 16, 32]
        .into_iter()
        .filter(|n| *n <= opts.max_swap)
    {
        let mut s = antipodal_fleet(base, n)?;
        s.name = format!("swap-{n}");
        // Long enough for the swap: the diameter at a fifth of the top speed.
        let d = (s.robots[0].goal[0] - s.robots[0].start[0])
            .hypot(s.robots[0].goal[1] - s.robots[0].start[1]);
        s.duration = (5.0 * d / s.v_bounds[1]).max(base.duration).ceil();
        s.validate()?;
        push(
            run_case(format!("swap-{n}"), &s, 0.0, opts.threads)?,
            &mut rows,
        );
        if opts.loss > 0.0 {
            push(
                run_case(
                    format!("swap-{n} loss {}", opts.loss),
                    &s,
                    opts.loss,
                    opts.threads,
                )?,
                &mut rows,
            );
        }
    }
    for seed in 1..=opts.random {
        let s = random_fleet(base, seed)?;
        push(run_case(s.name.clone(), &s, 0.0, opts.threads)?, &mut rows);
    }
    let mut s = base.clone();
    s.disturbance = base.disturbance.map(|w| 10.0 * w);
    s.duration = 2.0 * base.duration;
    s.name = format!("{}-10x-disturbance", base.name);
    // Arrival within what the tube of this disturbance can honour: twice the
    // controller's settle radius (the nominal ends within it, the true state within r_p
    // ≤ it of the nominal), or the scenario's tolerance when that is larger. Reporting
    // only: `goal_tolerance` does not enter control.
    let settle = s
        .controller_config()
        .build()
        .ok()
        .and_then(|c| tubefleet_mpc::Controller::new(&c, 0, [0.0; 3]).ok())
        .map_or(0.0, |c| c.settle_radius());
    s.goal_tolerance = s.goal_tolerance.max(2.0 * settle);
    s.validate()?;
    let case = format!("{}-10x-dist <={:.2}m", base.name, s.goal_tolerance);
    push(run_case(case, &s, 0.0, opts.threads)?, &mut rows);
    Ok(rows)
}

/// A random fleet for `seed`: 6–12 robots with starts and goals drawn uniformly in a
/// 3 × 3 m room (the base's parameters otherwise), 3–6 disc obstacles of radius
/// 0.08–0.15 m; every start and goal keeps 1.2·g_min from every other start (goal) and
/// g_min + d_safe + 0.05 m from every obstacle. Deterministic for a seed.
///
/// # Errors
/// [`ScenarioError`] when no valid draw was found (never for sane base parameters).
pub fn random_fleet(base: &Scenario, seed: u64) -> Result<Scenario, ScenarioError> {
    // The disturbance generator, as a uniform source of its own (robot id 0).
    let mut rng = Disturbance::new(seed, 0, [1.0; 3]);
    let mut u = |lo: f64, hi: f64| lo + (hi - lo) * 0.5 * (rng.sample()[0] + 1.0);
    let mut s = base.clone();
    s.name = format!("random-{seed}");
    s.seed = seed;
    s.workspace = [[0.0, 0.0], [3.0, 3.0]];
    s.duration = 3.0 * base.duration;
    let n = 6 + (u(0.0, 7.0).floor() as usize).min(6);
    let n_obs = 3 + (u(0.0, 4.0).floor() as usize).min(3);
    let inner = |p: [f64; 2], m: f64| [p[0].clamp(m, 3.0 - m), p[1].clamp(m, 3.0 - m)];
    s.obstacles = Vec::new();
    for _ in 0..n_obs {
        let c = inner([u(0.5, 2.5), u(0.5, 2.5)], 0.5);
        s.obstacles.push(Obstacle {
            center: c,
            radius: u(0.08, 0.15),
        });
    }
    let clear = |p: [f64; 2], s: &Scenario| {
        s.obstacles.iter().all(|o| {
            (p[0] - o.center[0]).hypot(p[1] - o.center[1]) >= o.radius + s.d_safe + s.g_min + 0.05
        })
    };
    let mut starts: Vec<[f64; 2]> = Vec::new();
    let mut goals: Vec<[f64; 2]> = Vec::new();
    let spacing = 1.2 * s.g_min;
    let far = |p: [f64; 2], set: &[[f64; 2]]| {
        set.iter()
            .all(|q| (p[0] - q[0]).hypot(p[1] - q[1]) >= spacing)
    };
    let margin = 0.3;
    for _ in 0..10_000 {
        if starts.len() == n {
            break;
        }
        let a = [u(margin, 3.0 - margin), u(margin, 3.0 - margin)];
        let b = [u(margin, 3.0 - margin), u(margin, 3.0 - margin)];
        let long = (a[0] - b[0]).hypot(a[1] - b[1]) >= 1.0;
        if long && clear(a, &s) && clear(b, &s) && far(a, &starts) && far(b, &goals) {
            starts.push(a);
            goals.push(b);
        }
    }
    if starts.len() < n {
        return Err(ScenarioError::Invalid {
            key: "robot".into(),
            message: format!("random fleet {seed}: no room for {n} robots"),
        });
    }
    s.robots = starts
        .iter()
        .zip(&goals)
        .enumerate()
        .map(|(i, (a, b))| {
            let heading = (b[1] - a[1]).atan2(b[0] - a[0]);
            RobotSpec {
                id: i as u32 + 1,
                start: [a[0], a[1], heading],
                goal: [b[0], b[1], heading],
            }
        })
        .collect();
    s.validate()?;
    Ok(s)
}

/// The table as text: one line per row (the held-tick share of each lossy swap size is its
/// `held` column), then the count of passing rows and of rows safe at the samples.
pub fn render(rows: &[Row]) -> String {
    use std::fmt::Write as _;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{:<30} {:>3} {:>7} {:>7} {:>6} {:>6} {:>7} {:>7} {:>6}  verdict",
        "case", "n", "arrived", "mean[s]", "ratio", "held", "fallbk", "min d", "clear"
    );
    for r in rows {
        let mean = r.mean_travel.map_or("-".into(), |t| format!("{t:.2}"));
        let ratio = r.mean_travel.map_or("-".into(), |t| {
            format!("{:.2}", t / r.straight_line.max(1e-9))
        });
        let verdict = if r.passed() {
            "ok".to_string()
        } else if !r.arrived {
            format!("FAIL: {} of {} arrived", r.arrived_count, r.robots)
        } else {
            format!("FAIL: {}", r.violations.join("; "))
        };
        let _ = writeln!(
            o,
            "{:<30} {:>3} {:>7} {:>7} {:>6} {:>5.1}% {:>6.1}% {:>7.3} {:>6.3}  {verdict}",
            r.case,
            r.robots,
            format!("{}/{}", r.arrived_count, r.robots),
            mean,
            ratio,
            100.0 * r.held,
            100.0 * r.fallback,
            r.min_distance,
            r.min_clearance,
        );
    }
    let passed = rows.iter().filter(|r| r.passed()).count();
    let safe_at_samples = rows
        .iter()
        .filter(|r| r.sample_violations.is_empty())
        .count();
    let _ = writeln!(
        o,
        "{passed}/{} rows pass (every robot arrived, safe in continuous time); {safe_at_samples}/{} safe at the samples",
        rows.len(),
        rows.len()
    );
    o
}

/// The paper's Table I (travel time per robot and mean \[s\]) beside this
/// implementation's, for a paper scenario (`crate::report::paper_column` recognises
/// it): the single-stage DMPC baseline (run for twice the scenario's duration, so that
/// the paper's 11 s can appear), DI-DTMPC with Stage 2 initialised from Stage 1 (the
/// paper's method) and from its own shifted previous plan. Same seed and parameters as
/// `s` otherwise.
///
/// # Errors
/// [`TableError`] when a controller cannot be built.
pub fn table_one(s: &Scenario) -> Result<String, TableError> {
    use crate::report::{PAPER_DI_DTMPC, PAPER_DMPC};
    use crate::scenario::{ControllerKind, Stage2Init};
    use std::fmt::Write as _;
    let variant = |kind: ControllerKind, init: Stage2Init, duration: f64| {
        let v = Scenario {
            controller: kind,
            stage2_init: init,
            duration,
            ..s.clone()
        };
        let res = sim::run(&v, SimOptions::default())?;
        Ok::<_, TableError>(evaluate(&v, &res.records, &res.final_states))
    };
    let long = s.duration.max(20.0);
    let cols = [
        ("DMPC", variant(ControllerKind::Dmpc, s.stage2_init, long)?),
        (
            "DI-DTMPC stage1",
            variant(ControllerKind::DiDtmpc, Stage2Init::Stage1, s.duration)?,
        ),
        (
            "DI-DTMPC shifted",
            variant(ControllerKind::DiDtmpc, Stage2Init::Shifted, s.duration)?,
        ),
    ];
    let cell = |t: Option<f64>| t.map_or_else(|| "-".to_string(), |t| format!("{t:.2}"));
    let mut o = String::new();
    let _ = writeln!(
        o,
        "Table I (travel time [s], seed {}): paper beside this implementation",
        s.seed
    );
    let _ = writeln!(
        o,
        "{:<8} {:>11} {:>8} {:>14} {:>16} {:>17}",
        "robot", "paper DMPC", "DMPC", "paper DI-DTMPC", "DI-DTMPC stage1", "DI-DTMPC shifted"
    );
    for i in 0..=s.robots.len() {
        let (name, pick): (String, Box<dyn Fn(&Metrics) -> Option<f64>>) = if i < s.robots.len() {
            (
                format!("robot {}", s.robots[i].id),
                Box::new(move |m: &Metrics| m.robots.get(i).and_then(|r| r.travel_time)),
            )
        } else {
            ("mean".into(), Box::new(|m: &Metrics| m.mean_travel_time))
        };
        let paper = |col: &[f64; 5]| cell(col.get(i.min(4)).copied());
        let _ = writeln!(
            o,
            "{:<8} {:>11} {:>8} {:>14} {:>16} {:>17}",
            name,
            paper(&PAPER_DMPC),
            cell(pick(&cols[0].1)),
            paper(&PAPER_DI_DTMPC),
            cell(pick(&cols[1].1)),
            cell(pick(&cols[2].1)),
        );
    }
    Ok(o)
}

/// The single-stage DMPC baseline of a case-study-2 file (Tables II and III,
/// `crate::report::paper_cost_rows` recognises it): the same scenario, seed and
/// duration with `controller = "dmpc"`, in lock step without loss, evaluated as the run
/// is (J_i per robot, mean solve time, arrival, connectivity, violations).
///
/// # Errors
/// [`TableError`] when the controller cannot be built.
pub fn dmpc_baseline(s: &Scenario) -> Result<Metrics, TableError> {
    let v = Scenario {
        controller: crate::scenario::ControllerKind::Dmpc,
        ..s.clone()
    };
    let res = sim::run(&v, SimOptions::default())?;
    Ok(evaluate(&v, &res.records, &res.final_states))
}
