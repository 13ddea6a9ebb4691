//! What a user checks after a run, computed from true states and applied inputs:
//! arrival and travel time, cost, minimum pairwise distance, obstacle clearance, input
//! and workspace violations, fallback ticks. Used by `fleet sim`, `fleet run`'s
//! recorder and the safety tests alike.

use crate::scenario::Scenario;
use crate::sim::TickRecord;
use tubefleet_mpc::model::{wrap_angle, Input, Integrator, RobotModel, State};
use tubefleet_mpc::TickStatus;

use serde::Serialize;

/// Median, 99th percentile and maximum of a set of samples (nearest rank).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quantiles {
    /// Median (nearest rank: the ⌈n/2⌉-th smallest sample).
    pub median: f64,
    /// 99th percentile (nearest rank).
    pub p99: f64,
    /// Largest sample.
    pub max: f64,
}

impl Quantiles {
    /// Quantiles of `samples`; `None` when there is none. NaN samples are ignored.
    pub fn of(samples: impl IntoIterator<Item = f64>) -> Option<Self> {
        let mut v: Vec<f64> = samples.into_iter().filter(|x| !x.is_nan()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| {
            let i = (q * v.len() as f64).ceil() as usize;
            v[i.clamp(1, v.len()) - 1]
        };
        Some(Self {
            median: rank(0.5),
            p99: rank(0.99),
            max: v[v.len() - 1],
        })
    }
}

/// Solve-time quantiles of a set of tick records \[ms\], per stage and for both stages
/// together (the sum of the two stages within one robot-tick).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SolveTimes {
    /// Stage 1 (the decoupled warm start; ~0 for DMPC, which has no Stage 1).
    pub stage1: Option<Quantiles>,
    /// Stage 2 (the tube MPC, or DMPC's single NLP).
    pub stage2: Option<Quantiles>,
    /// Stage 1 + Stage 2 of the same robot-tick.
    pub total: Option<Quantiles>,
}

impl SolveTimes {
    /// Quantiles over every record (one sample per robot per tick).
    pub fn of(records: &[TickRecord]) -> Self {
        Self {
            stage1: Quantiles::of(records.iter().map(|r| r.stage1_ms)),
            stage2: Quantiles::of(records.iter().map(|r| r.stage2_ms)),
            total: Quantiles::of(records.iter().map(|r| r.stage1_ms + r.stage2_ms)),
        }
    }
}

/// Per-robot figures.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotMetrics {
    /// Robot id.
    pub id: u32,
    /// First time after which the robot stays within `goal_tolerance` of its goal
    /// position (through the final state); `None` if never.
    pub travel_time: Option<f64>,
    /// Σ over ticks of ‖x − x_g‖²_Q + ‖u‖²_R on the true states and applied inputs.
    pub cost: f64,
    /// Whether `travel_time` is `Some`.
    pub reached: bool,
    /// Distance to the goal position at the end [m].
    pub final_distance: f64,
    /// Ticks that fell back to the previous plan.
    pub fallback_ticks: usize,
}

/// Fleet figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Metrics {
    /// Per robot, scenario order.
    pub robots: Vec<RobotMetrics>,
    /// Mean travel time over robots that arrived [s]; `None` if any did not arrive.
    pub mean_travel_time: Option<f64>,
    /// Smallest distance between any two robots in continuous time [m] (∞ for one
    /// robot): over the arcs between samples ([`arcs`], [`ARC_POINTS`] a step).
    pub min_pairwise_distance: f64,
    /// Smallest distance from a robot to an obstacle's surface in continuous time [m]
    /// (∞ without obstacles).
    pub min_obstacle_clearance: f64,
    /// [`Self::min_pairwise_distance`] at the samples only (the tick times).
    pub min_pairwise_distance_samples: f64,
    /// [`Self::min_obstacle_clearance`] at the samples only.
    pub min_obstacle_clearance_samples: f64,
    /// Largest amount by which an applied input left its bounds (0 when none).
    pub max_input_violation: f64,
    /// Largest distance by which a robot left the workspace in continuous time (0 when
    /// none).
    pub max_workspace_violation: f64,
    /// Ticks (robot-ticks) that fell back.
    pub fallback_ticks: usize,
    /// Largest distance between the robots of a `connectivity` pair in continuous time
    /// [m] (the arcs, and the samples); `None` without pairs.
    pub max_connectivity_distance: Option<f64>,
    /// Mean Stage 1 + Stage 2 solve time of a robot-tick [ms] (the paper's "mean solve
    /// time per input step"); `None` without solve times.
    pub mean_solve_ms: Option<f64>,
}

impl Metrics {
    /// Whether every safety check holds: separation ≥ g_min, clearance ≥ d_safe,
    /// inputs within bounds, positions inside the workspace (small float tolerance).
    pub fn is_safe(&self, s: &Scenario) -> bool {
        self.violations(s).is_empty()
    }

    /// Human-readable list of violated checks, in continuous time (the arcs between
    /// samples); empty when safe. This is what `fleet sim` and `fleet run` judge.
    pub fn violations(&self, s: &Scenario) -> Vec<String> {
        self.violations_of(
            s,
            self.min_pairwise_distance,
            self.min_obstacle_clearance,
            "",
        )
    }

    /// [`Self::violations`] with separation and clearance judged at the tick samples
    /// only: what the controller's constraints guarantee today (they hold at the
    /// samples; between samples the arc can cut a few millimetres into d_safe, the open
    /// part of the controller-redesign issue).
    pub fn violations_at_samples(&self, s: &Scenario) -> Vec<String> {
        self.violations_of(
            s,
            self.min_pairwise_distance_samples,
            self.min_obstacle_clearance_samples,
            " at the samples",
        )
    }

    fn violations_of(&self, s: &Scenario, pair: f64, clearance: f64, at: &str) -> Vec<String> {
        let eps = 1e-9;
        let mut v = Vec::new();
        if pair < s.g_min - eps {
            v.push(format!(
                "min pairwise distance{at} {pair:.4} m < g_min {}",
                s.g_min
            ));
        }
        if clearance < s.d_safe - eps {
            v.push(format!(
                "min obstacle clearance{at} {clearance:.4} m < d_safe {}",
                s.d_safe
            ));
        }
        if self.max_input_violation > eps {
            v.push(format!(
                "input outside bounds by {:.3e}",
                self.max_input_violation
            ));
        }
        if let (Some(c), Some(d)) = (&s.connectivity, self.max_connectivity_distance) {
            if d > c.max_distance + eps {
                v.push(format!(
                    "connectivity: a pair {d:.4} m apart > max_distance {}",
                    c.max_distance
                ));
            }
        }
        if self.max_workspace_violation > eps {
            v.push(format!(
                "position outside workspace by {:.3e} m",
                self.max_workspace_violation
            ));
        }
        v
    }

    /// Whether every robot arrived.
    pub fn all_reached(&self) -> bool {
        self.robots.iter().all(|r| r.reached)
    }
}

fn dist2(a: &State, b: &[f64]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Evaluates `records` (ordered by tick; any robot order) plus the final true states,
/// in continuous time on the [`arcs`] rebuilt from them.
pub fn evaluate(s: &Scenario, records: &[TickRecord], final_states: &[(u32, State)]) -> Metrics {
    evaluate_on(s, records, final_states, &arcs(s, records, final_states))
}

/// [`evaluate`] with the continuous-time figures (separation, clearance, workspace,
/// connectivity) taken on `arcs`, the motion between samples as measured (`fleet run`'s
/// truth stream, [`crate::sim::TruthStream`]) or rebuilt ([`arcs`]).
pub fn evaluate_on(
    s: &Scenario,
    records: &[TickRecord],
    final_states: &[(u32, State)],
    arcs: &std::collections::BTreeMap<u32, Vec<Option<State>>>,
) -> Metrics {
    let mut robots = Vec::with_capacity(s.robots.len());
    let mut min_obstacle_clearance_samples = f64::INFINITY;
    let mut max_input_violation: f64 = 0.0;
    let model = s.robot_model();
    let u_set = model.input_set(s.v_bounds, s.omega_bounds);
    for spec in &s.robots {
        let mut samples: Vec<(f64, State)> = records
            .iter()
            .filter(|r| r.robot == spec.id)
            .map(|r| (r.t, r.x))
            .collect();
        if let Some((_, xf)) = final_states.iter().find(|(id, _)| *id == spec.id) {
            samples.push((s.duration, *xf));
        }
        let g = spec.goal;
        let mut travel_time = None;
        for (t, x) in samples.iter().rev() {
            if dist2(x, &g) <= s.goal_tolerance {
                travel_time = Some(*t);
            } else {
                break;
            }
        }
        let mut cost = 0.0;
        let mut fallback_ticks = 0;
        for r in records.iter().filter(|r| r.robot == spec.id) {
            let e = [r.x[0] - g[0], r.x[1] - g[1], wrap_angle(r.x[2] - g[2])];
            cost += s.q[0] * e[0] * e[0] + s.q[1] * e[1] * e[1] + s.q[2] * e[2] * e[2];
            cost += s.r[0] * r.u[0] * r.u[0] + s.r[1] * r.u[1] * r.u[1];
            if let RobotModel::Omni3(_) = model {
                // The translational weight is isotropic (`r[0]` on v_y too).
                cost += s.r[0] * r.u[2] * r.u[2];
            }
            if matches!(r.status, TickStatus::Fallback(_)) {
                fallback_ticks += 1;
            }
            // The bounds, and an omni robot's wheel-speed rows.
            max_input_violation = max_input_violation.max(u_set.violation(&r.u));
        }
        for (_, x) in &samples {
            for o in &s.obstacles {
                min_obstacle_clearance_samples =
                    min_obstacle_clearance_samples.min(dist2(x, &o.center) - o.radius);
            }
        }
        let final_distance = samples.last().map_or(f64::NAN, |(_, x)| dist2(x, &g));
        robots.push(RobotMetrics {
            id: spec.id,
            reached: travel_time.is_some(),
            travel_time,
            cost,
            final_distance,
            fallback_ticks,
        });
    }
    // Pairwise distance at each sample time (records of one tick share k).
    let mut min_pairwise_distance_samples = f64::INFINITY;
    let mut by_k: std::collections::BTreeMap<u64, Vec<State>> = std::collections::BTreeMap::new();
    for r in records {
        by_k.entry(r.k).or_default().push(r.x);
    }
    let finals: Vec<State> = final_states.iter().map(|(_, x)| *x).collect();
    for xs in by_k.values().chain(std::iter::once(&finals)) {
        for a in 0..xs.len() {
            for b in a + 1..xs.len() {
                min_pairwise_distance_samples =
                    min_pairwise_distance_samples.min(dist2(&xs[a], &xs[b]));
            }
        }
    }
    let mean_travel_time = if robots.iter().all(|r| r.reached) && !robots.is_empty() {
        Some(robots.iter().filter_map(|r| r.travel_time).sum::<f64>() / robots.len() as f64)
    } else {
        None
    };
    let fallback_ticks = robots.iter().map(|r| r.fallback_ticks).sum();
    let c = continuous(s, arcs);
    let max_connectivity_distance = s.connectivity.as_ref().map(|cn| {
        let mut worst: f64 = 0.0;
        for p in &cn.pairs {
            if let (Some(a), Some(b)) = (arcs.get(&p[0]), arcs.get(&p[1])) {
                for (xa, xb) in a.iter().zip(b.iter()) {
                    if let (Some(xa), Some(xb)) = (xa, xb) {
                        worst = worst.max(dist2(xa, xb));
                    }
                }
            }
        }
        worst
    });
    Metrics {
        robots,
        mean_travel_time,
        min_pairwise_distance: c.min_pairwise_distance.min(min_pairwise_distance_samples),
        min_obstacle_clearance: c.min_obstacle_clearance.min(min_obstacle_clearance_samples),
        min_pairwise_distance_samples,
        min_obstacle_clearance_samples,
        max_input_violation: max_input_violation.max(0.0),
        max_workspace_violation: c.max_workspace_violation.max(0.0),
        fallback_ticks,
        max_connectivity_distance,
        mean_solve_ms: {
            let t: Vec<f64> = records
                .iter()
                .map(|r| r.stage1_ms + r.stage2_ms)
                .filter(|t| t.is_finite())
                .collect();
            (!t.is_empty()).then(|| t.iter().sum::<f64>() / t.len() as f64)
        },
    }
}

/// Points per sampling period of the continuous-time check (the arc is evaluated at
/// t_k + i·dt/ARC_POINTS, i = 0..ARC_POINTS).
pub const ARC_POINTS: usize = 10;

/// Each robot's true motion between samples on the grid t = j·dt/[`ARC_POINTS`]: from
/// x[k] the model integrated with the input applied on [t_k, t_k+1) (RK4 on each sub
/// step), plus the share s/dt of the step's residual x[k+1] − f(x[k], u[k]) (the
/// disturbance, or in a networked run everything the model does not capture), so that
/// the arc ends exactly at the next sample. Indexed by robot id; `None` where a
/// robot has no record.
pub fn arcs(
    s: &Scenario,
    records: &[TickRecord],
    final_states: &[(u32, State)],
) -> std::collections::BTreeMap<u32, Vec<Option<State>>> {
    let ticks = records.iter().map(|r| r.k + 1).max().unwrap_or(0) as usize;
    let len = ticks * ARC_POINTS + 1;
    let h = s.dt / ARC_POINTS as f64;
    let model = s.robot_model();
    let mut out = std::collections::BTreeMap::new();
    for spec in &s.robots {
        let mut at: Vec<Option<(State, Input)>> = vec![None; ticks + 1];
        for r in records.iter().filter(|r| r.robot == spec.id) {
            if let Some(slot) = at.get_mut(r.k as usize) {
                *slot = Some((r.x, r.u));
            }
        }
        let last = final_states
            .iter()
            .find(|(id, _)| *id == spec.id)
            .map(|f| f.1);
        let mut pts: Vec<Option<State>> = vec![None; len];
        for k in 0..ticks {
            let Some((x, u)) = at[k] else { continue };
            pts[k * ARC_POINTS] = Some(x);
            let next = at[k + 1]
                .map(|n| n.0)
                .or(if k + 1 == ticks { last } else { None });
            let Some(next) = next else { continue };
            let mut sub = [x; ARC_POINTS + 1];
            for i in 0..ARC_POINTS {
                sub[i + 1] = model.step(&sub[i], &u, h, Integrator::Rk4);
            }
            let end = sub[ARC_POINTS];
            let res = [
                next[0] - end[0],
                next[1] - end[1],
                wrap_angle(next[2] - end[2]),
            ];
            for (i, p) in sub.iter().enumerate().skip(1) {
                let f = i as f64 / ARC_POINTS as f64;
                let q = [p[0] + f * res[0], p[1] + f * res[1], p[2] + f * res[2]];
                pts[k * ARC_POINTS + i] = Some(q);
            }
        }
        if let Some(xf) = last {
            pts[len - 1] = Some(xf);
        }
        out.insert(spec.id, pts);
    }
    out
}

/// Safety figures of [`arcs`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousFigures {
    /// Smallest distance between two robots at the same grid time [m].
    pub min_pairwise_distance: f64,
    /// Smallest distance to an obstacle surface [m].
    pub min_obstacle_clearance: f64,
    /// Largest distance outside the workspace [m] (≤ 0: inside).
    pub max_workspace_violation: f64,
}

/// The continuous-time safety figures of a set of arcs.
pub fn continuous(
    s: &Scenario,
    arcs: &std::collections::BTreeMap<u32, Vec<Option<State>>>,
) -> ContinuousFigures {
    let [[x0, y0], [x1, y1]] = s.workspace;
    let mut f = ContinuousFigures {
        min_pairwise_distance: f64::INFINITY,
        min_obstacle_clearance: f64::INFINITY,
        max_workspace_violation: f64::NEG_INFINITY,
    };
    let all: Vec<&Vec<Option<State>>> = arcs.values().collect();
    for (a, pa) in all.iter().enumerate() {
        for x in pa.iter().flatten() {
            for o in &s.obstacles {
                f.min_obstacle_clearance =
                    f.min_obstacle_clearance.min(dist2(x, &o.center) - o.radius);
            }
            let w = (x0 - x[0]).max(x[0] - x1).max(y0 - x[1]).max(x[1] - y1);
            f.max_workspace_violation = f.max_workspace_violation.max(w);
        }
        for pb in all.iter().skip(a + 1) {
            for (xa, xb) in pa.iter().zip(pb.iter()) {
                if let (Some(xa), Some(xb)) = (xa, xb) {
                    f.min_pairwise_distance = f.min_pairwise_distance.min(dist2(xa, xb));
                }
            }
        }
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use tubefleet_mpc::model::step;
    use tubefleet_mpc::TickStatus;

    fn one_robot(obstacle_y: f64) -> Scenario {
        let text = format!(
            r#"
name = "arc"
dt = 0.2
horizon = 10
duration = 0.4
workspace = [[-1.0, -1.0], [3.0, 3.0]]
v_bounds = [0.0, 0.5]
omega_bounds = [-6.0, 6.0]
q = [1.0, 1.0, 0.1]
r = [0.1, 0.01]
g_min = 0.25
d_safe = 0.0
[[obstacle]]
center = [0.0, {obstacle_y}]
radius = 0.1
[[robot]]
id = 1
start = [-0.5, 0.0, 0.0]
goal = [2.0, 0.0, 0.0]
"#
        );
        Scenario::from_toml_str(&text).unwrap()
    }

    fn rec(k: u64, x: State, u: Input) -> TickRecord {
        TickRecord {
            k,
            t: k as f64 * 0.2,
            robot: 1,
            x,
            u,
            stage1_ms: 0.0,
            stage2_ms: 0.0,
            status: TickStatus::Solved,
            coupled: 0,
        }
    }

    /// A robot driving a half circle between two samples that are both far from an
    /// obstacle passes right by it in between: the continuous figure sees it.
    #[test]
    fn the_arc_between_two_samples_is_checked() {
        // Half a circle of radius 0.1 round the origin in one step: from (0, −0.1)
        // heading east to (0, 0.1) heading west, v = π·0.1/0.2, ω = π/0.2.
        let s = one_robot(0.1);
        let v = std::f64::consts::PI * 0.1 / 0.2;
        let w = std::f64::consts::PI / 0.2;
        let x0 = [0.0, -0.1, 0.0];
        let x1 = step(&x0, &[v, w], 0.2, Integrator::Rk4);
        let records = [rec(0, x0, [v, w, 0.0]), rec(1, x1, [0.0; 3])];
        let m = evaluate(&s, &records, &[(1, x1)]);
        // The arc swings out east to (0.1, 0) between the samples; the grid follows it.
        assert!(m.min_obstacle_clearance <= m.min_obstacle_clearance_samples);
        let a = arcs(&s, &records, &[(1, x1)]);
        let pts: Vec<State> = a[&1].iter().flatten().copied().collect();
        assert_eq!(pts.len(), 2 * ARC_POINTS + 1);
        let east = pts.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max);
        assert!((east - 0.1).abs() < 2e-3, "{east}");
    }

    /// An obstacle the arc cuts through but neither sample comes near.
    #[test]
    fn a_sample_only_check_would_miss_this_cut() {
        // Straight from (−0.2, 0) to (0.2, 0) past an obstacle at (0, 0.12), r = 0.1:
        // the samples are 0.133 m from its surface, the midpoint 0.02 m.
        let s = one_robot(0.12);
        let x0 = [-0.2, 0.0, 0.0];
        let x1 = [0.2, 0.0, 0.0];
        let records = [rec(0, x0, [2.0, 0.0, 0.0]), rec(1, x1, [0.0; 3])];
        let m = evaluate(&s, &records, &[(1, x1)]);
        assert!((m.min_obstacle_clearance_samples - (0.2f64.hypot(0.12) - 0.1)).abs() < 1e-9);
        assert!(
            (m.min_obstacle_clearance - 0.02).abs() < 1e-9,
            "{}",
            m.min_obstacle_clearance
        );
    }
}
