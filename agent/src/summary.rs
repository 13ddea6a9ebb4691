//! `summary.json`: what a user checks after a run, fixed in its core by `DESIGN.md`
//! ("CLI and outputs") and computed with [`metrics::evaluate`] on the true states.
//!
//! ```text
//! {
//!   "scenario": "paper-sim", "controller": "di-dtmpc", "seed": 1,
//!   "dt": 0.2, "horizon": 30, "duration": 10.0, "ticks": 50,
//!   "g_min": 0.25, "d_safe": 0.05, "goal_tolerance": 0.05,
//!   "robots": [ { "id": 1, "travel_time": 6.4 | null, "cost": 12.3, "reached": true,
//!                 "final_distance": 0.01, "fallback_ticks": 0 }, ... ],
//!   "fleet": {
//!     "mean_travel_time": 6.2 | null,          // null unless every robot arrived
//!     "min_pairwise_distance": 0.31 | null,    // continuous time; null with one robot
//!     "min_pairwise_distance_samples": 0.32 | null,  // at the tick samples only
//!     "closest_pair": { "robots": [1, 2], "t": 3.4, "distance": 0.31 } | null,
//!     "min_obstacle_clearance": 0.12 | null,   // continuous; null without obstacles
//!     "min_obstacle_clearance_samples": 0.13 | null,
//!     "max_input_violation": 0.0, "max_workspace_violation": 0.0,
//!     "fallback_ticks": 0,                     // robot-ticks that fell back
//!     "solve_budget_ms": 100.0, "over_budget_ticks": 0,  // Stage 1 + 2 over the budget
//!     "max_connectivity_distance": 1.42,       // only with `connectivity` pairs
//!     "truth_rate_hz": 50.0,                   // fleet run / record only: see below
//!     "solve_time_ms": { "stage1": { "median", "p99", "max" } | null,
//!                        "stage2": {...}, "total": {...} },
//!     "all_reached": true, "safe": true
//!   },
//!   "violations": [ "min pairwise distance 0.2100 m < g_min 0.25", ... ],
//!   "fallbacks": [ { "t": 1.2, "robot": 3, "reason": "SlackActive" }, ... ],
//!   "config": { ...the whole scenario as run... }
//! }
//! ```
//!
//! Units: seconds, metres, milliseconds (solve times). Travel time is the first sample
//! time after which the robot stays within `goal_tolerance` of its goal position through
//! the final state; `null` if it never does. Cost is Σ over ticks of
//! ‖x − x_g‖²_Q + ‖u‖²_R on true states and applied inputs. Distances and clearances are
//! taken at every sample including the final one; the continuous-time ones on the grid
//! of [`metrics::arcs`] (10 points a period): in `fleet sim` the arcs integrate the applied
//! input between samples, in `fleet run` / `fleet record` they are the recorded truth
//! stream interpolated onto that grid (`truth_rate_hz`: the slowest robot's poses per
//! second; [`crate::sim::TruthStream`]). JSON has no ∞: figures that are
//! infinite (no pair, no obstacle) are `null`. Solve-time quantiles are nearest rank
//! over every robot-tick ([`crate::metrics::Quantiles`]); `total` is Stage 1 + Stage 2 of
//! the same robot-tick.

use serde::Serialize;

use crate::metrics::SolveTimes;
use crate::metrics::{self, Metrics};
use crate::scenario::{ControllerKind, Scenario};
use crate::sim::SimResult;
use crate::trace::tick_time;
use tubefleet_mpc::model::State;
use tubefleet_mpc::TickStatus;

/// Per-robot entry of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotSummary {
    /// Robot id.
    pub id: u32,
    /// Travel time \[s\]; `None` (null) if the robot never settled at its goal.
    pub travel_time: Option<f64>,
    /// Closed-loop cost Σ ‖x − x_g‖²_Q + ‖u‖²_R.
    pub cost: f64,
    /// Whether the robot arrived.
    pub reached: bool,
    /// Distance to the goal position at the end \[m\].
    pub final_distance: f64,
    /// Ticks that fell back.
    pub fallback_ticks: usize,
}

/// When and where two robots came closest.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClosestPair {
    /// The two robot ids.
    pub robots: [u32; 2],
    /// Sample time \[s\].
    pub t: f64,
    /// Their distance \[m\].
    pub distance: f64,
}

/// Fleet entry of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FleetSummary {
    /// Mean travel time \[s\]; null unless every robot arrived.
    pub mean_travel_time: Option<f64>,
    /// Smallest robot–robot distance in continuous time (the arcs between samples)
    /// \[m\]; null with a single robot.
    pub min_pairwise_distance: Option<f64>,
    /// The same at the tick samples only \[m\].
    pub min_pairwise_distance_samples: Option<f64>,
    /// Where the smallest robot–robot distance happened.
    pub closest_pair: Option<ClosestPair>,
    /// Smallest robot–obstacle-surface distance in continuous time \[m\]; null
    /// without obstacles.
    pub min_obstacle_clearance: Option<f64>,
    /// The same at the tick samples only \[m\].
    pub min_obstacle_clearance_samples: Option<f64>,
    /// Largest amount an applied input left its bounds (0 when none).
    pub max_input_violation: f64,
    /// Largest distance a robot left the workspace \[m\] (0 when none).
    pub max_workspace_violation: f64,
    /// Robot-ticks that fell back to the shifted previous plan.
    pub fallback_ticks: usize,
    /// The scenario's solve budget of a tick \[ms\] (`solve_budget`, default dt/2).
    pub solve_budget_ms: f64,
    /// Robot-ticks whose Stage 1 + Stage 2 took longer than the budget
    /// ([`crate::realtime::over_budget_ticks`]: enforced by `fleet run`'s agents, only
    /// counted in lock step).
    pub over_budget_ticks: usize,
    /// Largest distance between the robots of a `connectivity` pair in continuous time
    /// \[m\]; absent without pairs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_connectivity_distance: Option<f64>,
    /// `fleet run` / `fleet record`: the continuous-time figures above come from the
    /// recorded truth stream, at this many poses per second of the slowest robot
    /// \[Hz\]; absent from `fleet sim` (its arcs integrate the applied inputs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth_rate_hz: Option<f64>,
    /// Solve-time quantiles \[ms\].
    pub solve_time_ms: SolveTimes,
    /// Every robot arrived.
    pub all_reached: bool,
    /// No safety check failed.
    pub safe: bool,
}

/// One tick that did not use a fresh plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FallbackEvent {
    /// Tick time \[s\].
    pub t: f64,
    /// Robot id.
    pub robot: u32,
    /// Why (the controller's `FallbackReason`).
    pub reason: String,
}

/// The whole `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Controller that ran.
    #[serde(with = "crate::scenario::ControllerKindDef")]
    pub controller: ControllerKind,
    /// Disturbance seed.
    pub seed: u64,
    /// Sampling period \[s\].
    pub dt: f64,
    /// Horizon N.
    pub horizon: usize,
    /// Simulated duration \[s\].
    pub duration: f64,
    /// Ticks simulated.
    pub ticks: usize,
    /// g_min \[m\].
    pub g_min: f64,
    /// d_safe \[m\].
    pub d_safe: f64,
    /// Arrival tolerance \[m\].
    pub goal_tolerance: f64,
    /// Per robot, scenario order.
    pub robots: Vec<RobotSummary>,
    /// Fleet figures.
    pub fleet: FleetSummary,
    /// Human-readable failed safety checks; empty when safe.
    pub violations: Vec<String>,
    /// Every fallback tick, in time order.
    pub fallbacks: Vec<FallbackEvent>,
    /// The scenario as run.
    pub config: Scenario,
}

/// Distance between two robots over time.
#[derive(Debug, Clone, PartialEq)]
pub struct PairSeries {
    /// The two robot ids (scenario order).
    pub robots: [u32; 2],
    /// `(t, distance)` on the continuous-time grid, finals included.
    pub samples: Vec<(f64, f64)>,
}

impl PairSeries {
    /// Smallest distance and its time.
    pub fn min(&self) -> Option<(f64, f64)> {
        self.samples
            .iter()
            .copied()
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }
}

/// Each robot's motion between the samples on the grid of [`metrics::arcs`]: the
/// measured one of a run that recorded a truth stream ([`SimResult::truth`]), else the
/// arcs rebuilt from the samples and inputs.
pub fn continuous_arcs(res: &SimResult) -> std::collections::BTreeMap<u32, Vec<Option<State>>> {
    match &res.truth {
        Some(t) => t.arcs.clone(),
        None => metrics::arcs(&res.scenario, &res.records, &res.final_states),
    }
}

/// Every robot pair's distance over time, in continuous time: on the grid of
/// [`metrics::arcs`] ([`metrics::ARC_POINTS`] points a period; [`continuous_arcs`]).
pub fn pair_distances(res: &SimResult) -> Vec<PairSeries> {
    let arcs = continuous_arcs(res);
    let h = res.scenario.dt / metrics::ARC_POINTS as f64;
    let ids: Vec<u32> = res.scenario.robots.iter().map(|r| r.id).collect();
    let mut out = Vec::new();
    for (a, ia) in ids.iter().enumerate() {
        for ib in ids.iter().skip(a + 1) {
            let (Some(pa), Some(pb)) = (arcs.get(ia), arcs.get(ib)) else {
                continue;
            };
            let samples = pa
                .iter()
                .zip(pb)
                .enumerate()
                .filter_map(|(j, (xa, xb))| {
                    let (xa, xb) = (xa.as_ref()?, xb.as_ref()?);
                    let t = (j as f64 * h * 1e9).round() / 1e9;
                    Some((t, (xa[0] - xb[0]).hypot(xa[1] - xb[1])))
                })
                .collect();
            out.push(PairSeries {
                robots: [*ia, *ib],
                samples,
            });
        }
    }
    out
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl Summary {
    /// The summary of a run, with its metrics.
    pub fn new(res: &SimResult) -> (Self, Metrics) {
        let s = &res.scenario;
        let m = metrics::evaluate_on(s, &res.records, &res.final_states, &continuous_arcs(res));
        let closest_pair = pair_distances(res)
            .iter()
            .filter_map(|p| p.min().map(|(t, d)| (p.robots, t, d)))
            .min_by(|a, b| a.2.total_cmp(&b.2))
            .map(|(robots, t, distance)| ClosestPair {
                robots,
                t,
                distance,
            });
        let fallbacks = res
            .records
            .iter()
            .filter_map(|r| match r.status {
                TickStatus::Solved => None,
                TickStatus::Fallback(reason) => Some(FallbackEvent {
                    t: tick_time(r.k, s.dt),
                    robot: r.robot,
                    reason: format!("{reason:?}"),
                }),
            })
            .collect();
        let violations = m.violations(s);
        let summary = Self {
            scenario: s.name.clone(),
            controller: s.controller,
            seed: s.seed,
            dt: s.dt,
            horizon: s.horizon,
            duration: s.duration,
            ticks: s.ticks(),
            g_min: s.g_min,
            d_safe: s.d_safe,
            goal_tolerance: s.goal_tolerance,
            robots: m
                .robots
                .iter()
                .map(|r| RobotSummary {
                    id: r.id,
                    travel_time: r.travel_time,
                    cost: r.cost,
                    reached: r.reached,
                    final_distance: r.final_distance,
                    fallback_ticks: r.fallback_ticks,
                })
                .collect(),
            fleet: FleetSummary {
                mean_travel_time: m.mean_travel_time,
                min_pairwise_distance: finite(m.min_pairwise_distance),
                min_pairwise_distance_samples: finite(m.min_pairwise_distance_samples),
                closest_pair,
                min_obstacle_clearance: finite(m.min_obstacle_clearance),
                min_obstacle_clearance_samples: finite(m.min_obstacle_clearance_samples),
                max_input_violation: m.max_input_violation,
                max_workspace_violation: m.max_workspace_violation,
                fallback_ticks: m.fallback_ticks,
                solve_budget_ms: s.solve_budget() * 1e3,
                over_budget_ticks: crate::realtime::over_budget_ticks(s, &res.records),
                max_connectivity_distance: m.max_connectivity_distance,
                truth_rate_hz: res
                    .truth
                    .as_ref()
                    .and_then(|t| t.rate_hz.iter().map(|r| r.1).min_by(f64::total_cmp)),
                solve_time_ms: SolveTimes::of(&res.records),
                all_reached: m.all_reached(),
                safe: violations.is_empty(),
            },
            violations,
            fallbacks,
            config: s.clone(),
        };
        (summary, m)
    }

    /// Pretty-printed JSON.
    ///
    /// # Errors
    /// Only if serialisation fails, which these types do not do in practice.
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string_pretty(self)
    }
}
