//! `tf-probe soak`: the operator and recorder of a long run. It changes every robot's goal
//! every `--goal-period-s` and watches ground truth and status, with memory that does not
//! grow with the run's length (the minima are kept, not the samples).
//!
//! Goals: the scenario's starts and goals are eight positions `P = [g1, s1, g2, s2, …]`;
//! in period `p` robot `i` (0-based) is sent `P[(2i + p) mod 8]`, so in even periods the
//! robots go to a rotation of the scenario's goals and in odd ones to a rotation of its
//! starts: targets are never shared and keep the scenario's spacing. Each goal is
//! re-sent every second with the period's sequence number (agents take a sequence once),
//! so an agent that restarts or missed it gets it.
//!
//! What it reports (`--out`, rewritten every minute and at the end):
//! - safety, **sampled**: the closest robot pair every 20 ms over the latest truth of each
//!   robot (each at most 60 ms old), the smallest obstacle clearance and the largest
//!   workspace excursion over every truth sample; violations against `g_min`, `d_safe`
//!   and the workspace; the same minima per window of `--window-s`;
//! - per robot: goals sent and reached (within goal tolerance before the next change)
//!   and the time to reach them; the longest silence of its truth and of its status (as
//!   this host received them); *lost* episodes, where neither was heard for more than
//!   `--lost-after-s`; agent restarts seen (a counter that went backwards); counters
//!   summed over every incarnation of the agent.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::{json, Value};
use tubefleet_agent::metrics::Quantiles;
use tubefleet_agent::node::now_unix_us;
use tubefleet_agent::scenario::Scenario;
use tubefleet_agent::zconf::ZenohArgs;
use tubefleet_proto::{self as proto, keys, Counters, Goal, Pose2, Status, Truth};

use crate::{each_robot, BoxError};

/// `tf-probe soak` options.
#[derive(Debug, clap::Args)]
pub struct SoakArgs {
    #[arg(long)]
    scenario: PathBuf,
    /// Tick 0 of the fleet's clock [UNIX ms]; the first goal period starts there.
    #[arg(long)]
    epoch_unix_ms: u64,
    /// Run this long after tick 0 [s].
    #[arg(long)]
    duration_s: f64,
    /// Change every goal this often [s].
    #[arg(long, default_value_t = 30.0)]
    goal_period_s: f64,
    /// Safety minima are also kept per window of this length [s].
    #[arg(long, default_value_t = 300.0)]
    window_s: f64,
    /// A robot unheard (neither truth nor status) for longer than this is lost [s].
    #[arg(long, default_value_t = 10.0)]
    lost_after_s: f64,
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// A minimum and where it happened.
#[derive(Debug, Clone)]
struct Min {
    value: f64,
    at: Value,
}

impl Min {
    fn new() -> Self {
        Self {
            value: f64::INFINITY,
            at: Value::Null,
        }
    }
    fn offer(&mut self, value: f64, at: impl FnOnce() -> Value) {
        if value < self.value {
            self.value = value;
            self.at = at();
        }
    }
    fn json(&self) -> Value {
        if self.value.is_finite() {
            json!(self.value)
        } else {
            Value::Null
        }
    }
}

/// Safety minima over one stretch of the run.
#[derive(Debug, Clone)]
struct Minima {
    pair: Min,
    clearance: Min,
    workspace_excursion: f64,
}

impl Minima {
    fn new() -> Self {
        Self {
            pair: Min::new(),
            clearance: Min::new(),
            workspace_excursion: f64::NEG_INFINITY,
        }
    }
}

#[derive(Debug, Default)]
struct Track {
    latest: Option<(u64, Pose2)>,
    truth_samples: u64,
    last_heard_us: Option<u64>,
    last_truth_rx_us: Option<u64>,
    longest_truth_gap_s: f64,
    last_status_rx_us: Option<u64>,
    longest_status_gap_s: f64,
    lost: bool,
    lost_episodes: u32,
    longest_unheard_s: f64,
    last_counters: Option<Counters>,
    /// Counters summed over the agent's incarnations (the finished ones).
    counters_done: Counters,
    restarts_seen: u32,
    goals_sent: u32,
    goals_reached: u32,
    reached_this_period: bool,
    reach_times_s: Vec<f64>,
}

fn add(a: &mut Counters, b: &Counters) {
    a.malformed += b.malformed;
    a.wrong_version += b.wrong_version;
    a.foreign_fleet += b.foreign_fleet;
    a.spoofed += b.spoofed;
    a.late_plans += b.late_plans;
    a.lost_neighbours += b.lost_neighbours;
    a.fallback_ticks += b.fallback_ticks;
    a.goals_taken += b.goals_taken;
    a.missing_odom += b.missing_odom;
}

/// Whether `new` belongs to a fresh incarnation of the agent that sent `old`: one of its
/// counters (which only grow within one incarnation) went backwards.
fn restarted(old: &Counters, new: &Counters) -> bool {
    new.goals_taken < old.goals_taken
        || new.fallback_ticks < old.fallback_ticks
        || new.late_plans < old.late_plans
        || new.missing_odom < old.missing_odom
        || new.lost_neighbours < old.lost_neighbours
}

struct State {
    s: Scenario,
    epoch_us: u64,
    /// The run's end: later samples are not counted [µs].
    end_us: u64,
    period_us: u64,
    window_us: u64,
    /// A robot unheard for longer than this is lost [µs].
    lost_us: u64,
    tracks: BTreeMap<u32, Track>,
    total: Minima,
    windows: Vec<Minima>,
    violations: u64,
    first_violations: Vec<String>,
    grid_points_all_robots: u64,
    period: u64,
}

impl State {
    fn since_epoch_s(&self, t_us: u64) -> f64 {
        t_us.saturating_sub(self.epoch_us) as f64 / 1e6
    }

    /// The overall minima and those of the window holding `t_us`.
    fn minima_at(&mut self, t_us: u64) -> [&mut Minima; 2] {
        let i = (t_us.saturating_sub(self.epoch_us) / self.window_us) as usize;
        while self.windows.len() <= i {
            self.windows.push(Minima::new());
        }
        [&mut self.total, &mut self.windows[i]]
    }

    fn violation(&mut self, what: String) {
        self.violations += 1;
        if self.first_violations.len() < 20 {
            self.first_violations.push(what);
        }
    }

    fn heard(&mut self, id: u32, now: u64) {
        let Some(tr) = self.tracks.get_mut(&id) else {
            return;
        };
        tr.lost = false;
        tr.last_heard_us = Some(now);
    }

    fn on_truth(&mut self, t: Truth, now: u64) {
        if now < self.epoch_us || t.stamp_us < self.epoch_us || t.stamp_us >= self.end_us {
            return;
        }
        let target = target(&self.s, t.robot, self.period);
        let tol = self.s.goal_tolerance;
        let ts = self.since_epoch_s(t.stamp_us);
        let period_start = self.epoch_us + self.period * self.period_us;
        let Some(tr) = self.tracks.get_mut(&t.robot) else {
            return;
        };
        if let Some(prev) = tr.last_truth_rx_us {
            tr.longest_truth_gap_s = tr.longest_truth_gap_s.max((now - prev) as f64 / 1e6);
        }
        tr.last_truth_rx_us = Some(now);
        tr.truth_samples += 1;
        tr.latest = Some((t.stamp_us, t.pose));
        let p = t.pose;
        if let Some(g) = target {
            if !tr.reached_this_period && (p.x - g[0]).hypot(p.y - g[1]) <= tol {
                tr.reached_this_period = true;
                tr.goals_reached += 1;
                tr.reach_times_s
                    .push(t.stamp_us.saturating_sub(period_start) as f64 / 1e6);
            }
        }
        self.heard(t.robot, now);
        let [[x0, y0], [x1, y1]] = self.s.workspace;
        let excursion = (x0 - p.x).max(p.x - x1).max(y0 - p.y).max(p.y - y1);
        let mut clear = Min::new();
        for (oi, o) in self.s.obstacles.iter().enumerate() {
            let c = (p.x - o.center[0]).hypot(p.y - o.center[1]) - o.radius;
            clear.offer(
                c,
                || json!({"robot": t.robot, "obstacle": oi, "t_s": ts, "clearance": c}),
            );
        }
        for m in self.minima_at(t.stamp_us) {
            m.workspace_excursion = m.workspace_excursion.max(excursion);
            let at = clear.at.clone();
            m.clearance.offer(clear.value, || at);
        }
        if clear.value < self.s.d_safe - 1e-9 {
            self.violation(format!(
                "t {ts:.2} s: robot {} clearance {:.4} m < d_safe {}",
                t.robot, clear.value, self.s.d_safe
            ));
        }
        if excursion > 1e-9 {
            self.violation(format!(
                "t {ts:.2} s: robot {} outside the workspace by {excursion:.3e} m",
                t.robot
            ));
        }
    }

    fn on_status(&mut self, st: Status, now: u64) {
        if now < self.epoch_us {
            return;
        }
        let Some(tr) = self.tracks.get_mut(&st.robot) else {
            return;
        };
        if let Some(prev) = tr.last_status_rx_us {
            tr.longest_status_gap_s = tr.longest_status_gap_s.max((now - prev) as f64 / 1e6);
        }
        tr.last_status_rx_us = Some(now);
        if let Some(old) = tr.last_counters {
            if restarted(&old, &st.counters) {
                tr.restarts_seen += 1;
                add(&mut tr.counters_done, &old);
            }
        }
        tr.last_counters = Some(st.counters);
        self.heard(st.robot, now);
    }

    /// The closest pair now, over the latest truth of each robot at most 60 ms old; and
    /// who has gone unheard.
    fn sample(&mut self, now: u64) {
        let fresh: Vec<(u32, Pose2)> = self
            .tracks
            .iter()
            .filter_map(|(id, tr)| {
                tr.latest
                    .filter(|(ts, _)| now.saturating_sub(*ts) <= 60_000)
                    .map(|(_, p)| (*id, p))
            })
            .collect();
        if fresh.len() == self.s.robots.len() {
            self.grid_points_all_robots += 1;
        }
        let ts = self.since_epoch_s(now);
        let mut pair = Min::new();
        for a in 0..fresh.len() {
            for b in a + 1..fresh.len() {
                let d = (fresh[a].1.x - fresh[b].1.x).hypot(fresh[a].1.y - fresh[b].1.y);
                pair.offer(
                    d,
                    || json!({"robots": [fresh[a].0, fresh[b].0], "t_s": ts, "distance": d}),
                );
            }
        }
        for m in self.minima_at(now) {
            let at = pair.at.clone();
            m.pair.offer(pair.value, || at);
        }
        if pair.value < self.s.g_min - 1e-9 {
            let w = pair.at.to_string();
            self.violation(format!(
                "t {ts:.2} s: pair distance {:.4} m < g_min {}: {w}",
                pair.value, self.s.g_min
            ));
        }
        let lost_us = self.lost_us;
        for tr in self.tracks.values_mut() {
            let since = tr.last_heard_us.unwrap_or(self.epoch_us);
            let unheard = now.saturating_sub(since);
            tr.longest_unheard_s = tr.longest_unheard_s.max(unheard as f64 / 1e6);
            if unheard > lost_us && !tr.lost {
                tr.lost = true;
                tr.lost_episodes += 1;
            }
        }
    }

    fn report(&self, now: u64, args: &SoakArgs) -> Value {
        let minima = |m: &Minima| {
            json!({
                "min_pairwise_distance": m.pair.json(),
                "closest": m.pair.at,
                "min_obstacle_clearance": m.clearance.json(),
                "nearest_obstacle": m.clearance.at,
                "max_workspace_excursion": if m.workspace_excursion.is_finite() { json!(m.workspace_excursion) } else { Value::Null },
            })
        };
        let robots: serde_json::Map<String, Value> = self
            .tracks
            .iter()
            .map(|(id, tr)| {
                let mut total = tr.counters_done;
                if let Some(c) = &tr.last_counters {
                    add(&mut total, c);
                }
                let q = Quantiles::of(tr.reach_times_s.iter().copied());
                (
                    id.to_string(),
                    json!({
                        "truth_samples": tr.truth_samples,
                        "goals_sent": tr.goals_sent,
                        "goals_reached": tr.goals_reached,
                        "reach_time_s": q.map(|q| json!({"median": q.median, "max": q.max})),
                        "longest_truth_gap_s": tr.longest_truth_gap_s,
                        "longest_status_gap_s": tr.longest_status_gap_s,
                        "longest_unheard_s": tr.longest_unheard_s,
                        "lost_episodes": tr.lost_episodes,
                        "lost_at_end": tr.lost,
                        "restarts_seen": tr.restarts_seen,
                        "counters_total": serde_json::to_value(total).unwrap_or_default(),
                    }),
                )
            })
            .collect();
        let mut r = minima(&self.total);
        r["scenario"] = json!(self.s.name);
        r["elapsed_s"] = json!(self.since_epoch_s(now));
        r["duration_s"] = json!(args.duration_s);
        r["goal_period_s"] = json!(args.goal_period_s);
        r["goal_periods"] = json!(self.period + 1);
        r["minima_kind"] = json!("sampled: pairs every 20 ms over each robot's latest truth (at most 60 ms old), obstacles and workspace at every truth sample (50 Hz)");
        r["windows"] = json!(self
            .windows
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let mut w = minima(m);
                w["from_s"] = json!(i as f64 * args.window_s);
                w
            })
            .collect::<Vec<_>>());
        r["grid_points_all_robots"] = json!(self.grid_points_all_robots);
        r["violations_count"] = json!(self.violations);
        r["violations"] = json!(self.first_violations);
        r["robots"] = Value::Object(robots);
        r
    }
}

/// Robot `id`'s goal in period `p` (see the module comment); None for a robot not in
/// the scenario.
fn target(s: &Scenario, id: u32, p: u64) -> Option<[f64; 3]> {
    let i = s.robots.iter().position(|r| r.id == id)?;
    let n = s.robots.len();
    let k = (2 * i + p as usize) % (2 * n);
    let r = &s.robots[k / 2];
    Some(if k % 2 == 0 { r.goal } else { r.start })
}

/// Runs the soak's operator and recorder until `--duration-s` after tick 0.
pub async fn run(args: &SoakArgs) -> Result<(), BoxError> {
    if !(args.goal_period_s >= 1.0 && args.window_s > 0.0 && args.duration_s > 0.0) {
        return Err("soak: --goal-period-s must be ≥ 1 and --window-s, --duration-s > 0".into());
    }
    let s = Scenario::from_file(&args.scenario)?;
    let fleet = s.name.clone();
    let tag = proto::fleet_tag(&fleet);
    let epoch_us = args.epoch_unix_ms * 1000;
    let end_us = epoch_us + (args.duration_s * 1e6) as u64;
    let state = Arc::new(Mutex::new(State {
        tracks: s.robots.iter().map(|r| (r.id, Track::default())).collect(),
        epoch_us,
        end_us,
        period_us: (args.goal_period_s * 1e6) as u64,
        window_us: (args.window_s * 1e6) as u64,
        lost_us: (args.lost_after_s * 1e6) as u64,
        total: Minima::new(),
        windows: Vec::new(),
        violations: 0,
        first_violations: Vec::new(),
        grid_points_all_robots: 0,
        period: 0,
        s,
    }));
    let session = zenoh::open(zenoh::Config::try_from(&args.zenoh)?).await?;
    let _truth = each_robot(
        &session,
        &fleet,
        keys::all_truth(&fleet),
        &state,
        |g, _, t: Truth| {
            g.on_truth(t, now_unix_us());
        },
    )
    .await?;
    let _status = each_robot(
        &session,
        &fleet,
        keys::all_status(&fleet),
        &state,
        move |g, _, s: Status| {
            if s.fleet == tag {
                g.on_status(s, now_unix_us());
            }
        },
    )
    .await?;

    let mut next_goals = epoch_us;
    let mut next_report = epoch_us + 60_000_000;
    loop {
        tokio::time::sleep(Duration::from_millis(20)).await;
        let now = now_unix_us();
        if now >= end_us {
            break;
        }
        if now < epoch_us {
            continue;
        }
        let goals: Vec<(u32, u32, [f64; 3])> = {
            let mut g = state.lock().map_err(|_| "poisoned")?;
            g.sample(now);
            let p = (now - epoch_us) / g.period_us;
            if p != g.period {
                g.period = p;
                for tr in g.tracks.values_mut() {
                    tr.reached_this_period = false;
                }
            }
            if now < next_goals {
                Vec::new()
            } else {
                next_goals = now + 1_000_000;
                let ids: Vec<u32> = g.tracks.keys().copied().collect();
                let mut v = Vec::new();
                for id in ids {
                    if let Some(t) = target(&g.s, id, p) {
                        v.push((id, p as u32 + 1, t));
                    }
                }
                v
            }
        };
        for (id, seq, t) in goals {
            let goal = Goal {
                fleet: tag,
                robot: id,
                seq,
                pose: Pose2 {
                    x: t[0],
                    y: t[1],
                    theta: t[2],
                },
            };
            if session
                .put(keys::goal(&fleet, id), proto::encode(&goal))
                .await
                .is_ok()
            {
                if let Ok(mut g) = state.lock() {
                    if let Some(tr) = g.tracks.get_mut(&id) {
                        // Counted once per period (the re-sends are the same goal).
                        if tr.goals_sent < seq {
                            tr.goals_sent = seq;
                        }
                    }
                }
            }
        }
        if now >= next_report {
            next_report = now + 60_000_000;
            write(&state, now, args)?;
        }
    }
    write(&state, now_unix_us(), args)?;
    let _ = session.close().await;
    Ok(())
}

fn write(state: &Mutex<State>, now: u64, args: &SoakArgs) -> Result<(), BoxError> {
    let r = state.lock().map_err(|_| "poisoned")?.report(now, args);
    let tmp = args.out.with_extension("tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&r)?)?;
    std::fs::rename(&tmp, &args.out)?;
    Ok(())
}
