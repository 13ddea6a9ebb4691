//! The networked agent: one robot's controller as a Zenoh node. A thin adapter around
//! [`tubefleet_mpc::Controller`] and [`crate::neighbours::NeighbourTable`].
//!
//! One control period at tick k (time `epoch + k·dt` on the shared clock):
//! 1. drain what arrived: plans, presence, goals, odometry;
//! 2. state estimate: the latest pose from the chosen source — the gateway's odometry
//!    (composed with the scenario start pose when the gateway reports in its own start
//!    frame) or an external pose source on `truth` (motion capture; the loopback
//!    simulator) — carried forward (by the scenario's robot model) with the command
//!    being applied to when this tick's command will land (tick + lateness + recent
//!    solve time + hop, at most dt/2), or, if none arrived within two periods, the
//!    previous plan's prediction x*[k|k−1] (counted as `missing_odom`);
//! 3. Stage 1, Stage 2 (neighbours per the table's rules), control law — except at the
//!    agent's first tick with a pose, which announces a stationary plan and commands
//!    zero, so that every pair holds a pair of plans before anyone moves (also after a
//!    restart); before its first pose the agent publishes no plan and commands zero,
//!    and warns when none has come 5 s after start (again each time the wait doubles):
//!    an agent whose gateway is outside the mesh is not silent.
//!    The two stages have the scenario's `solve_budget` on the monotonic clock
//!    ([`crate::realtime`], "The solve budget"): a stage that runs out keeps the best
//!    plan that passed its checks or falls back (`OverBudget`); each tick over the
//!    budget is logged and counted, and its solve times in the status show it;
//! 4. publish `cmd` to the gateway, the quantised plan, and the status.
//!
//! The command is a [`proto::OmniCmd`]: (v, ω) and, for `model = "omni3"`, the lateral
//! velocity v_y of u = [v_x, ω, v_y]. A unicycle's v_y is 0, and a command with v_y = 0
//! is exactly the bytes of the plain [`Cmd`] inside it, so a unicycle fleet's wire is
//! unchanged and a differential-drive gateway reads it as before. The status carries
//! v and ω only (v is v_x for an omni robot).
//!
//! Fleet e-stop (`tubefleet/<fleet>/estop`): the agent latches it by the gateways' rules
//! ([`proto::EstopLatch`]), logs each change, and while it holds publishes the e-stop
//! in its status ([`Status::estop`]), commands zero and publishes a plan that stands
//! where the robot is (the announcing plan of step 3), so that its neighbours neither
//! treat it as moving nor lose it; the controller is not run. On the release it starts
//! over as a restarted agent does: a fresh controller (the stale plan of before the stop
//! is dropped), one announcing tick, then solves.
//!
//! On SIGINT/SIGTERM the agent commands zero velocity, withdraws its liveliness token
//! and exits 0.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use tubefleet_proto::{self as proto, keys, Cmd, Goal, Odom, PlanMsg, Pose2, Status, Truth};

use crate::neighbours::{NeighbourRules, NeighbourTable, TickNeighbour};
use crate::realtime::{agent_config, solve_deadline, GATEWAY_TIMEOUT_S};
use crate::scenario::Scenario;
use tubefleet_mpc::model::{wrap_angle, State};
use tubefleet_mpc::{Controller, Neighbour, TickOutput, TickStatus};

/// In which frame the gateway's odometry is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OdomFrame {
    /// Relative to where the robot was at power-up, which is its scenario start pose.
    Start,
    /// Already in the scenario's world frame.
    World,
}

/// Where the agent's state estimate x[k] comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PoseSource {
    /// The gateway's wheel odometry (`odom`): dead reckoning, drifts with wheel slip.
    Odom,
    /// An external pose source on `truth` (motion capture, or the loopback simulator's
    /// true pose), in the world frame — as in the paper's experiments.
    Truth,
}

/// Agent options beyond the scenario.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    /// Robot id (its `[[robot]]` entry).
    pub id: u32,
    /// UNIX time [ms] of tick 0 of the shared clock (0: ticks aligned to the epoch).
    pub epoch_unix_ms: u64,
    /// Stop after this many ticks (None: run until signalled).
    pub max_ticks: Option<u64>,
    /// Odometry frame.
    pub odom_frame: OdomFrame,
    /// State estimate source.
    pub pose_source: PoseSource,
    /// Extra clearance [m] for what a real-time loop adds to the scenario's disturbance
    /// model; see [`crate::realtime::realtime_scenario`].
    pub realtime_margin: f64,
    /// How long past the tick to wait for a neighbour's plan that has just gone missing
    /// (see [`NeighbourTable::awaited`]) before solving without it [ms]; 0: never wait.
    pub plan_grace_ms: u64,
}

/// How many recent solve times predict this tick's (their maximum).
const RECENT_SOLVES: usize = 5;

/// Allowance for the `cmd` hop from agent to gateway to wheels [µs].
const COMMAND_HOP_US: u64 = 2_000;
/// Seconds without any pose since start before the agent warns that its gateway (or pose
/// source) has not been heard; again each time the wait has doubled.
const NO_POSE_WARNING_S: f64 = 5.0;

/// Default [`NodeOptions::plan_grace_ms`]: 40 ms, a fifth of paper-sim's period. A
/// neighbour whose plan is late constrains this robot from an older plan (the
/// `tubefleet_mpc::coupling` rows for late neighbours, more cautious than its fresh
/// plan would need), and a plan lost once on a TCP link comes
/// again about 200 ms after it was sent (Linux's loss probe waits out a delayed ACK
/// when it is the only segment in flight): just after the next tick has started. The
/// wait is part of the tick's lateness, which the pose is carried forward over, and
/// the lead is capped at dt/2.
pub const DEFAULT_PLAN_GRACE_MS: u64 = 40;

/// Errors that stop an agent before or while it runs.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The robot id is not in the scenario.
    #[error("robot id {0} is not in the scenario (no [[robot]] with that id)")]
    UnknownRobot(u32),
    /// The controller could not be built.
    #[error(transparent)]
    Controller(#[from] tubefleet_mpc::ConfigError),
    /// Zenoh failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn zerr(e: zenoh::Error) -> NodeError {
    NodeError::Zenoh(e.to_string())
}

/// Microseconds since the UNIX epoch.
pub fn now_unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

#[derive(Default)]
struct Inbox {
    /// Sender's key robot, payload, arrival [µs since the Unix epoch].
    plans: Vec<(u32, Vec<u8>, u64)>,
    presence: Vec<(u32, bool)>,
    goals: Vec<Vec<u8>>,
    /// Latest pose, when it arrived, and the sender's stamp.
    odom: Option<(Pose2, u64, u64)>,
    odom_bad: u32,
    estop: Vec<proto::EstopInput>,
}

/// Feeds received plan payloads to the table (our own, echoed by the all-plans
/// subscription, is skipped) and their latencies to `latency`.
fn take_plans(
    table: &mut NeighbourTable,
    latency: &mut Latencies,
    own: u32,
    plans: Vec<(u32, Vec<u8>, u64)>,
) {
    for (r, bytes, arrived) in plans {
        if r == own {
            continue;
        }
        let older_before = table.older_senders().get(&r).copied();
        match table.on_plan(r, &bytes) {
            Ok(stamp) => {
                latency.push(arrived.saturating_sub(stamp));
                let older = table.older_senders().get(&r).copied();
                if let (Some(v), None) = (older, older_before) {
                    tracing::warn!(
                        from = r,
                        version = v,
                        ours = proto::PROTOCOL_VERSION,
                        "neighbour speaks an older protocol version (read as such): upgrade it"
                    );
                }
            }
            Err(e) => tracing::debug!(from = r, ?e, "plan payload dropped"),
        }
    }
}

fn compose(start: &State, p: &Pose2) -> State {
    let (s, c) = start[2].sin_cos();
    [
        start[0] + c * p.x - s * p.y,
        start[1] + s * p.x + c * p.y,
        wrap_angle(start[2] + p.theta),
    ]
}

/// Runs one robot's agent until `max_ticks` or a signal.
///
/// # Errors
/// [`NodeError`] when the robot is unknown, the controller cannot be built or the
/// Zenoh session cannot be opened.
pub async fn run(
    scenario: Scenario,
    zcfg: zenoh::Config,
    opts: NodeOptions,
) -> Result<(), NodeError> {
    let spec = *scenario
        .robot(opts.id)
        .ok_or(NodeError::UnknownRobot(opts.id))?;
    let fleet = scenario.name.clone();
    let tag = proto::fleet_tag(&fleet);
    let cfg = agent_config(&scenario, opts.realtime_margin)?;
    let mut ctl = Controller::new(&cfg, spec.id, spec.goal)?;
    let dt = scenario.dt;
    let rules = NeighbourRules::for_scenario(&scenario, GATEWAY_TIMEOUT_S + 0.1);
    let mut table = NeighbourTable::new(tag, spec.id, rules);
    let mut latency = Latencies::default();
    // The neighbours the last tick yielded to (a new yield is logged once).
    let mut yielding_to: Vec<u32> = Vec::new();

    let session = zenoh::open(zcfg).await.map_err(zerr)?;
    let inbox = Arc::new(Mutex::new(Inbox::default()));

    let ib = inbox.clone();
    let fleet_c = fleet.clone();
    let _plans = session
        .declare_subscriber(keys::all_plans(&fleet))
        .callback(move |s| {
            if let Some(r) = keys::robot_of(&fleet_c, s.key_expr().as_str()) {
                if let Ok(mut i) = ib.lock() {
                    i.plans
                        .push((r, s.payload().to_bytes().into_owned(), now_unix_us()));
                }
            }
        })
        .await
        .map_err(zerr)?;
    let ib = inbox.clone();
    let fleet_c = fleet.clone();
    let _alive = session
        .liveliness()
        .declare_subscriber(keys::all_alive(&fleet))
        .history(true)
        .callback(move |s| {
            if let Some(r) = keys::robot_of(&fleet_c, s.key_expr().as_str()) {
                if let Ok(mut i) = ib.lock() {
                    i.presence
                        .push((r, s.kind() == zenoh::sample::SampleKind::Put));
                }
            }
        })
        .await
        .map_err(zerr)?;
    let ib = inbox.clone();
    let _goal = session
        .declare_subscriber(keys::goal(&fleet, spec.id))
        .callback(move |s| {
            if let Ok(mut i) = ib.lock() {
                i.goals.push(s.payload().to_bytes().into_owned());
            }
        })
        .await
        .map_err(zerr)?;
    let ib = inbox.clone();
    let pose_key = match opts.pose_source {
        PoseSource::Odom => keys::odom(&fleet, spec.id),
        PoseSource::Truth => keys::truth(&fleet, spec.id),
    };
    let source = opts.pose_source;
    let _pose = session
        .declare_subscriber(pose_key.clone())
        .callback(move |s| {
            let bytes = s.payload().to_bytes();
            let pose = match source {
                PoseSource::Odom => proto::decode::<Odom>(&bytes)
                    .ok()
                    .filter(|o| o.robot == spec.id)
                    .map(|o| (o.pose, o.stamp_us)),
                PoseSource::Truth => proto::decode::<Truth>(&bytes)
                    .ok()
                    .filter(|t| t.robot == spec.id)
                    .map(|t| (t.pose, t.stamp_us)),
            };
            if let Ok(mut i) = ib.lock() {
                match pose {
                    Some((p, stamp)) => i.odom = Some((p, now_unix_us(), stamp)),
                    None => i.odom_bad += 1,
                }
            }
        })
        .await
        .map_err(zerr)?;
    let ib = inbox.clone();
    let _estop = session
        .declare_subscriber(keys::estop(&fleet))
        .callback(move |s| {
            let input = match proto::decode::<proto::Estop>(&s.payload().to_bytes()) {
                Ok(m) => proto::EstopInput::Msg(m),
                Err(e) => proto::EstopInput::Undecodable(e),
            };
            if let Ok(mut i) = ib.lock() {
                i.estop.push(input);
            }
        })
        .await
        .map_err(zerr)?;
    let cmd_pub = session
        .declare_publisher(keys::cmd(&fleet, spec.id))
        .await
        .map_err(zerr)?;
    let plan_pub = session
        .declare_publisher(keys::plan(&fleet, spec.id))
        .await
        .map_err(zerr)?;
    let status_pub = session
        .declare_publisher(keys::status(&fleet, spec.id))
        .await
        .map_err(zerr)?;
    let token = session
        .liveliness()
        .declare_token(keys::alive(&fleet, spec.id))
        .await
        .map_err(zerr)?;
    tracing::info!(robot = spec.id, fleet = %fleet, "agent up");

    let dt_us = (dt * 1e6).round() as u64;
    let epoch_us = opts.epoch_unix_ms.saturating_mul(1000);
    let tick_time = |k: u64| epoch_us + k * dt_us;
    let now_tick = || now_unix_us().saturating_sub(epoch_us).div_ceil(dt_us);
    let mut k = now_tick();
    let mut first_k = k;
    // Command sequence numbers start from the clock (ms), so that a restarted agent's
    // commands are newer than its predecessor's at the gateway.
    let mut seq: u32 = (now_unix_us() / 1000) as u32;
    let mut waiting_logged = false;
    // While no pose has come: when to say so loudly (seconds since start, doubling).
    let started = Instant::now();
    let mut no_pose_warn_at = NO_POSE_WARNING_S;
    let mut ever_posed = false;
    let mut counters = proto::Counters::default();
    let mut over_budget_ticks: u64 = 0;
    let budget_ms = scenario.solve_budget() * 1e3;
    let mut last_goal_seq: Option<u32> = None;
    let mut x_est: State = spec.start;
    let plant = scenario.robot_model();
    let mut last_u = [0.0; 3];
    let mut recent_solve_us: Vec<u64> = Vec::with_capacity(RECENT_SOLVES);
    let mut estop = proto::EstopLatch::new(tag);
    let mut reannounce = false;
    let mut stop = Box::pin(shutdown_signal());

    loop {
        if let Some(m) = opts.max_ticks {
            if k - first_k >= m {
                break;
            }
        }
        // Sleep until tick k on the shared clock, or stop.
        let wait = tick_time(k).saturating_sub(now_unix_us());
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_micros(wait)) => {}
            _ = &mut stop => break,
        }
        let (plans, presence, goals, odom, estop_in) = match inbox.lock() {
            Ok(mut i) => {
                counters.malformed += std::mem::take(&mut i.odom_bad);
                (
                    std::mem::take(&mut i.plans),
                    std::mem::take(&mut i.presence),
                    std::mem::take(&mut i.goals),
                    i.odom,
                    std::mem::take(&mut i.estop),
                )
            }
            Err(_) => (Vec::new(), Vec::new(), Vec::new(), None, Vec::new()),
        };
        if take_estop(&mut estop, spec.id, &estop_in) {
            // Released: start over like a restarted agent (see the module docs).
            ctl = Controller::new(&cfg, spec.id, ctl.goal())?;
            reannounce = true;
        }
        for (r, alive) in presence {
            table.on_presence(r, alive, k);
        }
        take_plans(&mut table, &mut latency, spec.id, plans);
        // A neighbour's plan that has just gone missing is likely on its way: wait for
        // it a little (a late neighbour's rows come from an older, less precise plan).
        let grace_end = tick_time(k) + opts.plan_grace_ms * 1000;
        let (mut waited, mut stopping) = (false, false);
        while now_unix_us() < grace_end && table.awaited(k) > 0 {
            waited = true;
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_millis(1)) => {}
                _ = &mut stop => {
                    stopping = true;
                    break;
                }
            }
            let plans = match inbox.lock() {
                Ok(mut i) => std::mem::take(&mut i.plans),
                Err(_) => Vec::new(),
            };
            take_plans(&mut table, &mut latency, spec.id, plans);
        }
        if waited {
            tracing::debug!(
                k,
                waited_ms = now_unix_us().saturating_sub(tick_time(k)) / 1000,
                still_missing = table.awaited(k),
                "waited for late plans"
            );
        }
        if stopping {
            break;
        }
        for bytes in goals {
            match proto::decode::<Goal>(&bytes) {
                Ok(g) if g.fleet != tag => counters.foreign_fleet += 1,
                Ok(g) if g.robot != spec.id => counters.spoofed += 1,
                Ok(g)
                    if ![g.pose.x, g.pose.y, g.pose.theta]
                        .iter()
                        .all(|v| v.is_finite()) =>
                {
                    // A NaN goal would make every cost NaN and the robot fall back for
                    // good: refused, counted as malformed, the current goal kept.
                    counters.malformed += 1;
                    tracing::warn!(
                        x = g.pose.x,
                        y = g.pose.y,
                        theta = g.pose.theta,
                        "goal refused: not finite"
                    );
                }
                Ok(g) => {
                    if last_goal_seq != Some(g.seq) {
                        last_goal_seq = Some(g.seq);
                        counters.goals_taken += 1;
                        tracing::info!(x = g.pose.x, y = g.pose.y, "new goal");
                        ctl.set_goal([g.pose.x, g.pose.y, g.pose.theta]);
                    }
                }
                Err(proto::DecodeError::Version(_)) => counters.wrong_version += 1,
                Err(_) => counters.malformed += 1,
            }
        }
        // State estimate.
        let fresh = odom.filter(|(_, at, _)| now_unix_us().saturating_sub(*at) <= 2 * dt_us);
        ever_posed |= fresh.is_some();
        if fresh.is_none() && ctl.previous_plan().is_none() {
            // No pose yet (just started, or restarted while the robot stood elsewhere
            // than its scenario start): nothing to announce. A plan at a guessed pose
            // makes the neighbours avoid the wrong place, and the control law would
            // pull the robot towards it. Wait with the wheels at zero; the first tick
            // with a pose is the announcing one.
            if !waiting_logged {
                tracing::info!(robot = spec.id, "waiting for a first pose");
                waiting_logged = true;
            }
            let waited = started.elapsed().as_secs_f64();
            if !ever_posed && waited >= no_pose_warn_at {
                tracing::warn!(
                    robot = spec.id,
                    key = %pose_key,
                    "no pose in {waited:.0} s since start: is this robot's gateway (or pose \
                     source) running, and in this fleet's Zenoh mesh (fleet name, \
                     certificates, endpoints)? No plan is published and the command is zero"
                );
                no_pose_warn_at *= 2.0;
            }
            first_k = k + 1;
            seq = seq.wrapping_add(1);
            if let Err(e) = cmd_pub.put(proto::encode(&zero_cmd(spec.id, seq))).await {
                tracing::warn!("cmd publish failed: {e}");
            }
            k = (k + 1).max(now_tick().saturating_sub(1));
            continue;
        }
        x_est = match (fresh, ctl.previous_plan()) {
            (Some((p, _, stamp)), _) => {
                let x = match (opts.pose_source, opts.odom_frame) {
                    (PoseSource::Odom, OdomFrame::Start) => compose(&spec.start, &p),
                    _ => [p.x, p.y, p.theta],
                };
                // Carry the pose forward with the input being applied (sender and agent
                // clocks agree to within clock sync) to when this tick's command will
                // land: the tick, plus how late this tick started, plus the solve time
                // (the slowest of the last few ticks) and the hop to the gateway. Until
                // then the robot keeps the previous command; planning from the tick's
                // state instead put robots up to a solve time × v_max (2 cm on a loaded
                // machine) inside their obstacle margins.
                let late = now_unix_us().saturating_sub(tick_time(k));
                let solve = recent_solve_us.iter().copied().max().unwrap_or(0);
                let lead = (late + solve + COMMAND_HOP_US).min(dt_us / 2);
                let age = (tick_time(k) + lead)
                    .saturating_sub(stamp)
                    .min(2 * dt_us + lead) as f64
                    / 1e6;
                if age > 0.0 {
                    plant.step(&x, &last_u, age, scenario.integrator)
                } else {
                    x
                }
            }
            (None, Some(p)) => {
                counters.missing_odom += 1;
                p.state_at(k)
            }
            (None, None) => x_est,
        };
        let held = table.for_tick(k);
        let neighbours: Vec<Neighbour<'_>> = held.iter().map(TickNeighbour::neighbour).collect();
        let (out, stage1_ms, stage2_ms) = if k == first_k || reannounce || estop.engaged() {
            // Announce before moving (see `TickOutput::announce`); while e-stopped, stand.
            reannounce = false;
            (TickOutput::announce(k, &x_est, scenario.horizon), 0.0, 0.0)
        } else {
            let t0 = Instant::now();
            let deadline = solve_deadline(&scenario, t0);
            ctl.stage1_within(k, &x_est, &neighbours, Some(&deadline));
            let stage1_ms = t0.elapsed().as_secs_f64() * 1e3;
            let t1 = Instant::now();
            let out = ctl.stage2_within(k, &x_est, &neighbours, Some(&deadline));
            let solved = t0.elapsed();
            if recent_solve_us.len() == RECENT_SOLVES {
                recent_solve_us.remove(0);
            }
            recent_solve_us.push(solved.as_micros().min(u64::MAX as u128) as u64);
            (out, stage1_ms, t1.elapsed().as_secs_f64() * 1e3)
        };
        last_u = out.u;
        if stage1_ms + stage2_ms > budget_ms || out.over_budget() {
            over_budget_ticks += 1;
            tracing::warn!(
                k,
                stage1_ms,
                stage2_ms,
                budget_ms,
                cut = out.over_budget(),
                over_budget_ticks,
                "tick over its solve budget"
            );
        }
        if tracing::enabled!(tracing::Level::DEBUG) {
            // The closest approach of this tick's plan to each neighbour's plan used
            // (id, distance [m], horizon step): the pair rows keep it ≥ g' + 2 r_p.
            let gaps: Vec<(u32, f64, u64)> = held
                .iter()
                .filter(|nb| {
                    !matches!(nb.role, tubefleet_mpc::NeighbourRole::Late { extra_margin }
                        if extra_margin.is_infinite())
                })
                .map(|nb| {
                    (0..=scenario.horizon as u64)
                        .map(|i| {
                            let (a, b) = (out.plan.state_at(k + i), nb.plan.state_at(k + i));
                            ((a[0] - b[0]).hypot(a[1] - b[1]), i)
                        })
                        .fold((nb.id, f64::INFINITY, 0), |m, (d, i)| {
                            if d < m.1 {
                                (nb.id, d, i)
                            } else {
                                m
                            }
                        })
                })
                .collect();
            tracing::debug!(
                k,
                x = ?x_est,
                z = ?out.plan.states.first(),
                u = ?out.u,
                u_nominal = ?out.u_nominal,
                status = ?out.status,
                coupled = ?out.coupled,
                gaps = ?gaps,
                "tick"
            );
        }
        if !out.yielding.is_empty() && out.yielding != yielding_to {
            tracing::info!(k, to = ?out.yielding, x = ?x_est, "yielding to neighbours");
        }
        yielding_to.clone_from(&out.yielding);
        let fallback = matches!(out.status, TickStatus::Fallback(_));
        if let TickStatus::Fallback(reason) = out.status {
            counters.fallback_ticks += 1;
            tracing::warn!(
                k,
                ?reason,
                slack = out.stage2.max_slack,
                slack_step = out.stage2.max_slack_step,
                violation = out.stage2.rollout_violation,
                x = ?x_est,
                "tick fell back to the shifted previous plan"
            );
        }
        seq = seq.wrapping_add(1);
        let cmd = Cmd {
            robot: spec.id,
            seq,
            stamp_us: now_unix_us(),
            v: out.u[0],
            omega: out.u[1],
        };
        let goal = ctl.goal();
        let dist = (x_est[0] - goal[0]).hypot(x_est[1] - goal[1]);
        let flags = u8::from(fallback) | (u8::from(out.plan.parked) << 1);
        // The lateral velocity of an omni robot rides as the optional tail; a unicycle
        // has none (its v_y is 0 by the input set; a plain `Cmd` on the wire, whatever
        // the controller's third component).
        let vy = if plant.nu() == 3 { out.u[2] } else { 0.0 };
        let cmd = proto::OmniCmd { cmd, vy };
        if let Err(e) = cmd_pub.put(proto::encode(&cmd)).await {
            tracing::warn!("cmd publish failed: {e}");
        }
        match PlanMsg::new(tag, spec.id, k, now_unix_us(), flags, &out.plan.states) {
            Ok(p) => {
                if let Err(e) = plan_pub.put(proto::encode(&p)).await {
                    tracing::warn!("plan publish failed: {e}");
                }
            }
            Err(e) => tracing::warn!("plan not published: {e}"),
        }
        let tc = table.counters();
        let all = proto::Counters {
            malformed: tc.malformed + counters.malformed,
            wrong_version: tc.wrong_version + counters.wrong_version,
            foreign_fleet: tc.foreign_fleet + counters.foreign_fleet,
            spoofed: tc.spoofed + counters.spoofed,
            late_plans: tc.late_plans,
            lost_neighbours: tc.lost_neighbours,
            ..counters
        };
        let status = Status {
            fleet: tag,
            robot: spec.id,
            k,
            pose: Pose2 {
                x: x_est[0],
                y: x_est[1],
                theta: x_est[2],
            },
            dist_to_goal: dist as f32,
            stage1_ms: stage1_ms as f32,
            stage2_ms: stage2_ms as f32,
            neighbours: out.coupled.len().min(255) as u8,
            reached: dist <= scenario.goal_tolerance,
            counters: all,
            v: out.u[0],
            omega: out.u[1],
            fallback,
            fallback_reason: match out.status {
                TickStatus::Fallback(r) => r.code(),
                TickStatus::Solved => 0,
            },
            plan_latency_us: latency.figures(),
            estop: estop.engaged(),
        };
        if let Err(e) = status_pub.put(proto::encode(&status)).await {
            tracing::warn!("status publish failed: {e}");
        }
        // Next tick; if this one overran, skip to the current one (never tick twice late).
        k = (k + 1).max(now_tick().saturating_sub(1));
    }
    // Stop the robot, leave the fleet.
    seq = seq.wrapping_add(1);
    let _ = cmd_pub.put(proto::encode(&zero_cmd(spec.id, seq))).await;
    drop(token);
    let _ = session.close().await;
    tracing::info!(
        robot = spec.id,
        fallback_ticks = counters.fallback_ticks,
        over_budget_ticks,
        "agent stopped"
    );
    Ok(())
}

/// Feeds e-stop inputs to the latch, logging what each did; whether the stop was lifted
/// (it holds no longer, and it held before).
fn take_estop(latch: &mut proto::EstopLatch, robot: u32, inputs: &[proto::EstopInput]) -> bool {
    let before = latch.engaged();
    for input in inputs {
        if let proto::EstopInput::Undecodable(e) = input {
            tracing::warn!(
                robot,
                "undecodable payload on the e-stop key ({e}): stopping"
            );
        }
        match latch.on_input(input) {
            proto::EstopOutcome::Engaged => {
                tracing::warn!(robot, "fleet e-stop engaged: standing still until released");
            }
            proto::EstopOutcome::Released => tracing::warn!(robot, "fleet e-stop released"),
            proto::EstopOutcome::StaleRelease { newest_engage } => {
                tracing::warn!(robot, ?newest_engage, "stale e-stop release ignored");
            }
            proto::EstopOutcome::ForeignFleet(f) => {
                tracing::warn!(robot, fleet = f, "another fleet's e-stop ignored");
            }
            proto::EstopOutcome::StillEngaged | proto::EstopOutcome::NotEngaged => {}
        }
    }
    before && !latch.engaged()
}

/// The latencies of the last [`Latencies::KEPT`] plans received [µs].
#[derive(Debug, Default)]
struct Latencies {
    recent: std::collections::VecDeque<u32>,
}

impl Latencies {
    const KEPT: usize = 1000;

    fn push(&mut self, us: u64) {
        if self.recent.len() == Self::KEPT {
            self.recent.pop_front();
        }
        self.recent.push_back(us.min(u64::from(u32::MAX)) as u32);
    }

    /// Median, p99 and max (nearest rank); zeros when none.
    fn figures(&self) -> [u32; 3] {
        crate::metrics::Quantiles::of(self.recent.iter().map(|&u| f64::from(u)))
            .map_or([0; 3], |q| [q.median as u32, q.p99 as u32, q.max as u32])
    }
}

/// A command to stand still, stamped now.
fn zero_cmd(robot: u32, seq: u32) -> Cmd {
    Cmd {
        robot,
        seq,
        stamp_us: now_unix_us(),
        v: 0.0,
        omega: 0.0,
    }
}

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match (
            signal(SignalKind::interrupt()),
            signal(SignalKind::terminate()),
        ) {
            (Ok(mut i), Ok(mut t)) => {
                tokio::select! {
                    _ = i.recv() => {}
                    _ = t.recv() => {}
                }
            }
            _ => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
